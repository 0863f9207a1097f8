# QA plots per CVCVCVCV pattern, the check against the virtual speaker's truth, the report.


def qa_inputs(wc):
    sweeps = sweeps_of_pattern(wc.speaker, wc.pattern)
    d = f"{DERIVED}/{wc.speaker}"
    return {
        "headcorrect": [f"{d}/headcorrect/{s}.h5" for s in sweeps],
        "parameters": [f"{d}/parameters/{s}.h5" for s in sweeps],
        "segments": [f"{d}/segments/{s}.h5" for s in sweeps],
        "targets": [f"{d}/targets/{s}.h5" for s in sweeps],
        "lipwidth": [f"{d}/lipwidth/{s}.h5" for s in sweeps],
        # ancient: a plot is redrawn when its own sweep changes, not every time another sweep
        # moves the corpus normalisation (docs/WORKFLOW.md; --forcerun qa_pattern redraws all)
        "normalisation": ancient(f"{d}/normalisation.json"),
    }


rule qa_pattern:
    input:
        unpack(qa_inputs),
    output:
        report(
            f"{REPORTS}/qa/{{speaker}}/{{pattern}}.png",
            caption="../report/qa_pattern.rst",
            category="QA per pattern",
            subcategory="{speaker}",
            labels={"speaker": "{speaker}", "pattern": "{pattern}"},
        ),
    params:
        video=lambda wc: [ROWS[(wc.speaker, s)]["video"] or "" for s in sweeps_of_pattern(wc.speaker, wc.pattern)],
    log:
        "logs/{speaker}/qa/{pattern}.log",
    threads: 1
    resources:
        mem_mb=1000,
        runtime=5,
    shell:
        "{PY} qa --pattern {wildcards.pattern} --headcorrect {input.headcorrect:q}"
        " --parameters {input.parameters:q} --segments {input.segments:q}"
        " --targets {input.targets:q} --lipwidth {input.lipwidth:q}"
        " --normalisation {input.normalisation:q} --video {params.video:q}"
        " --out {output:q} > {log:q} 2>&1"


if DEMO_MODE:

    rule demo_check:
        input:
            db=f"{DERIVED}/{{speaker}}/pattern_db.h5",
            model=f"{DERIVED}/{{speaker}}/models/dominance.h5",
            truth=f"{DEMO['folder']}/{{speaker}}/ground_truth.h5",
            headcorrect=lambda wc: per_sweep(f"{DERIVED}/{{speaker}}/headcorrect/{{sweep}}.h5", wc.speaker),
            lipwidth=lambda wc: per_sweep(f"{DERIVED}/{{speaker}}/lipwidth/{{sweep}}.h5", wc.speaker),
        output:
            f"{DERIVED}/{{speaker}}/demo_check.json",
        log:
            "logs/{speaker}/demo_check.log",
        threads: 1
        resources:
            mem_mb=2000,
            runtime=10,
        shell:
            "{PY} report --demo-check --db {input.db:q} --model {input.model:q}"
            " --truth {input.truth:q} --headcorrect {input.headcorrect:q}"
            " --lipwidth {input.lipwidth:q} --out {output:q} > {log:q} 2>&1"


def report_inputs(wildcards):
    d = DERIVED
    inp = {
        "qa": [f"{REPORTS}/qa/{s}/{p}.png" for s in SPEAKERS for p in patterns_of(s)],
        "lipwidth_qa": [f"{REPORTS}/qa/{s}/lipwidth/{w}.png" for s in SPEAKERS for w in SWEEPS[s]],
        "db": [f"{d}/{s}/pattern_db.h5" for s in SPEAKERS],
        "normalisation": [f"{d}/{s}/normalisation.json" for s in SPEAKERS],
        "model": [f"{d}/{s}/models/dominance.h5" for s in SPEAKERS],
        "seed_model": [f"{d}/{s}/models/dominance_seed.h5" for s in SPEAKERS],
        "evaluation": [f"{d}/{s}/evaluation.json" for s in SPEAKERS],
        "stages": [f"{d}/{s}/{stage}/{w}.h5" for s in SPEAKERS for w in SWEEPS[s]
                   for stage in ("ingest", "headcorrect", "lipwidth", "segments", "parameters", "targets")],
    }
    if DEMO_MODE:
        inp["demo_check"] = [f"{d}/{s}/demo_check.json" for s in SPEAKERS]
    return inp


rule report:
    input:
        unpack(report_inputs),
    output:
        f"{REPORTS}/index.html",
    params:
        demo_check=lambda wc, input: list(input.demo_check) if DEMO_MODE else [],
    log:
        "logs/report.log",
    threads: 1
    resources:
        mem_mb=4000,
        runtime=20,
    shell:
        "{PY} report --derived {DERIVED:q} --reports {REPORTS:q} --speakers {SPEAKERS:q}"
        " --demo-check-files {params.demo_check:q} --out {output:q} > {log:q} 2>&1"
