# The dominance model (seed 2.4) fitted to the pattern database (seed 4.2), per parameter in
# parallel, by bounded least squares and by the seed's random search; the cross-validation
# (from the database alone, beside the fits); then the evaluation.


rule fit_dominance:
    input:
        f"{DERIVED}/{{speaker}}/pattern_db.h5",
    output:
        lsq=f"{DERIVED}/{{speaker}}/models/fit/{{param}}.lsq.h5",
        seed=f"{DERIVED}/{{speaker}}/models/fit/{{param}}.seed.h5",
    params:
        options=opts("fit"),
    conda:
        "../envs/pipeline.yaml"
    log:
        "logs/{speaker}/fit_dominance/{param}.log",
    threads: 1
    resources:
        mem_mb=1000,
        runtime=lambda wc: 10 + int((config["fit"]["random_search_seconds"] or 0) / 60),
    shell:
        "python -m pipeline fit-dominance --db {input:q} --param {wildcards.param} --out {output.lsq:q}"
        " --seed-out {output.seed:q} --options {params.options:q} > {log:q} 2>&1"


rule merge_dominance:
    input:
        lsq=lambda wc: [f"{DERIVED}/{wc.speaker}/models/fit/{p}.lsq.h5" for p in PARAMETERS],
        seed=lambda wc: [f"{DERIVED}/{wc.speaker}/models/fit/{p}.seed.h5" for p in PARAMETERS],
    output:
        h5=f"{DERIVED}/{{speaker}}/models/dominance.h5",
        json=f"{DERIVED}/{{speaker}}/models/dominance.json",
        seed_h5=f"{DERIVED}/{{speaker}}/models/dominance_seed.h5",
        seed_json=f"{DERIVED}/{{speaker}}/models/dominance_seed.json",
    conda:
        "../envs/pipeline.yaml"
    log:
        "logs/{speaker}/merge_dominance.log",
    threads: 1
    resources:
        mem_mb=500,
        runtime=5,
    shell:
        "(python -m pipeline merge-dominance --inputs {input.lsq:q} --out {output.h5:q} --json {output.json:q}"
        " && python -m pipeline merge-dominance --inputs {input.seed:q} --out {output.seed_h5:q}"
        " --json {output.seed_json:q}) > {log:q} 2>&1"


rule cross_validate:
    input:
        f"{DERIVED}/{{speaker}}/pattern_db.h5",
    output:
        f"{DERIVED}/{{speaker}}/cross_validation.json",
    params:
        options=opts("fit"),
    conda:
        "../envs/pipeline.yaml"
    log:
        "logs/{speaker}/cross_validate.log",
    # it needs only the database: it runs while the models are fitted, and first, since the
    # evaluation waits for it and it is the longest of them
    priority: 1
    threads: 2
    resources:
        mem_mb=2000,
        runtime=20,
    shell:
        "python -m pipeline cross-validate --db {input:q} --out {output:q} --threads {threads}"
        " --options {params.options:q} > {log:q} 2>&1"


rule evaluate:
    input:
        db=f"{DERIVED}/{{speaker}}/pattern_db.h5",
        cv=f"{DERIVED}/{{speaker}}/cross_validation.json",
        model=f"{DERIVED}/{{speaker}}/models/dominance.h5",
        seed_model=f"{DERIVED}/{{speaker}}/models/dominance_seed.h5",
    output:
        csv=f"{DERIVED}/{{speaker}}/evaluation.csv",
        json=f"{DERIVED}/{{speaker}}/evaluation.json",
        png=report(
            f"{REPORTS}/figures/{{speaker}}/evaluation.png",
            caption="../report/evaluation.rst",
            category="Evaluation",
            subcategory="{speaker}",
        ),
    params:
        options=opts("fit"),
    conda:
        "../envs/pipeline.yaml"
    log:
        "logs/{speaker}/evaluate.log",
    threads: 1
    resources:
        mem_mb=2000,
        runtime=10,
    shell:
        "python -m pipeline evaluate --db {input.db:q} --cv {input.cv:q} --model {input.model:q}"
        " --seed-model {input.seed_model:q} --out {output.csv:q} --json {output.json:q}"
        " --plot {output.png:q} --options {params.options:q} > {log:q} 2>&1"
