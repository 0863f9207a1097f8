# QA plots per CVCVCVCV pattern, the check against the virtual speaker's truth, the report.


rule qa_pattern:
    input:
        unpack(qa_inputs),
    output:
        png=report(
            f"{REPORTS}/qa/{{speaker}}/{{pattern}}.png",
            caption="../report/qa_pattern.rst",
            category="QA per pattern",
            subcategory="{speaker}",
            labels={"speaker": "{speaker}", "pattern": "{pattern}"},
        ),
        thumbnail=f"{REPORTS}/qa/{{speaker}}/{{pattern}}.thumb.jpg",
    params:
        files=qa_files,
    conda:
        "../envs/pipeline.yaml"
    log:
        "logs/{speaker}/qa/{pattern}.log",
    threads: 1
    resources:
        mem_mb=1000,
        runtime=5,
    shell:
        "python -m pipeline qa --pattern {wildcards.pattern} --headcorrect {params.files[headcorrect]:q}"
        " --parameters {params.files[parameters]:q} --segments {params.files[segments]:q}"
        " --targets {params.files[targets]:q} --lipwidth {params.files[lipwidth]:q}"
        " --normalisation {input.normalisation:q} --video {params.files[video]:q}"
        " --out {output.png:q} --thumbnail {output.thumbnail:q} > {log:q} 2>&1"


if DEMO_MODE:

    rule demo_check:
        input:
            db=f"{DERIVED}/{{speaker}}/pattern_db.h5",
            model=f"{DERIVED}/{{speaker}}/models/dominance.h5",
            truth=f"{DEMO['folder']}/{{speaker}}/ground_truth.h5",
        output:
            f"{DERIVED}/{{speaker}}/demo_check.json",
        params:
            # every sweep's job is upstream of the database (docs/WORKFLOW.md)
            lipwidth=lambda wc: per_sweep(f"{DERIVED}/{{speaker}}/lipwidth/{{sweep}}.h5", wc.speaker),
            headcorrect=lambda wc: per_sweep(f"{DERIVED}/{{speaker}}/headcorrect/{{sweep}}.h5", wc.speaker),
        conda:
            "../envs/pipeline.yaml"
        log:
            "logs/{speaker}/demo_check.log",
        threads: 1
        resources:
            mem_mb=2000,
            runtime=10,
        shell:
            "python -m pipeline demo-check --db {input.db:q} --model {input.model:q}"
            " --truth {input.truth:q} --headcorrect {params.headcorrect:q}"
            " --lipwidth {params.lipwidth:q} --out {output:q} > {log:q} 2>&1"


rule report:
    input:
        unpack(report_inputs),
    output:
        f"{REPORTS}/index.html",
    params:
        demo_check=lambda wc, input: list(input.demo_check) if DEMO_MODE else [],
        derived=lambda wc, input: str(Path(input.db[0]).parents[1]),
        reports=lambda wc, output: str(Path(output[0]).parent),
        speakers=SPEAKERS,
    conda:
        "../envs/pipeline.yaml"
    log:
        "logs/report.log",
    threads: 2
    resources:
        mem_mb=4000,
        runtime=20,
    shell:
        "python -m pipeline report --derived {params.derived:q} --reports {params.reports:q}"
        " --speakers {params.speakers:q}"
        " --demo-check-files {params.demo_check:q} --out {output:q} --threads {threads}"
        " > {log:q} 2>&1"
