# Labelled utterances (sweeps of kind `other`): the token table and token pattern database,
# the dominance model fitted to the utterance chains, the evaluation by utterance. Their
# helper functions are in rules/common.smk (section "labelled utterances").


rule tokens:
    input:
        normalisation=f"{DERIVED}/{{speaker}}/normalisation.json",
    output:
        csv=f"{DERIVED}/{{speaker}}/tokens.csv",
        db=f"{DERIVED}/{{speaker}}/token_db.json",
    params:
        session=session_file,
        # from the same jobs as the normalisation's inputs (one input per upstream job)
        targets=lambda wc: per_sweep(f"{DERIVED}/{{speaker}}/targets/{{sweep}}.h5", wc.speaker),
    conda:
        "../envs/pipeline.yaml"
    log:
        "logs/{speaker}/tokens.log",
    threads: 1
    resources:
        mem_mb=2000,
        runtime=10,
    shell:
        "python -m pipeline tokens --speaker {wildcards.speaker:q} --session {params.session:q}"
        " --targets {params.targets:q} --normalisation {input.normalisation:q}"
        " --csv {output.csv:q} --out {output.db:q} > {log:q} 2>&1"


rule token_fit:
    input:
        normalisation=f"{DERIVED}/{{speaker}}/normalisation.json",
    output:
        f"{DERIVED}/{{speaker}}/models/token_dominance.json",
    params:
        session=session_file,
        targets=lambda wc: per_sweep(f"{DERIVED}/{{speaker}}/targets/{{sweep}}.h5", wc.speaker),
        options=opts("fit"),
    conda:
        "../envs/pipeline.yaml"
    log:
        "logs/{speaker}/token_fit.log",
    threads: 2
    resources:
        mem_mb=2000,
        runtime=20,
    shell:
        "python -m pipeline token-fit --session {params.session:q} --targets {params.targets:q}"
        " --normalisation {input.normalisation:q} --out {output:q} --threads {threads}"
        " --options {params.options:q} > {log:q} 2>&1"


rule utterance_eval:
    input:
        normalisation=f"{DERIVED}/{{speaker}}/normalisation.json",
    output:
        json=f"{DERIVED}/{{speaker}}/utterance_eval.json",
        png=f"{REPORTS}/figures/{{speaker}}/utterance_eval.png",
    params:
        session=session_file,
        targets=lambda wc: per_sweep(f"{DERIVED}/{{speaker}}/targets/{{sweep}}.h5", wc.speaker),
        parameters=lambda wc: per_sweep(f"{DERIVED}/{{speaker}}/parameters/{{sweep}}.h5", wc.speaker),
        options=opts("fit", "synthesis"),
    conda:
        "../envs/pipeline.yaml"
    log:
        "logs/{speaker}/utterance_eval.log",
    threads: 2
    resources:
        mem_mb=2000,
        runtime=30,
    shell:
        "python -m pipeline utterance-eval --session {params.session:q} --targets {params.targets:q}"
        " --parameters {params.parameters:q} --normalisation {input.normalisation:q}"
        " --out {output.json:q} --plot {output.png:q} --threads {threads}"
        " --options {params.options:q} > {log:q} 2>&1"
