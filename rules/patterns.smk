# Aggregates per speaker: corpus normalisation (seed 2.1) and the pattern database (seed 2.3).


rule normalise:
    input:
        # every sweep's job, one file each (one input per upstream job, docs/WORKFLOW.md)
        sweeps=sweep_jobs,
    output:
        f"{DERIVED}/{{speaker}}/normalisation.json",
    params:
        targets=lambda wc: per_sweep(f"{DERIVED}/{{speaker}}/targets/{{sweep}}.h5", wc.speaker),
        parameters=lambda wc: per_sweep(f"{DERIVED}/{{speaker}}/parameters/{{sweep}}.h5", wc.speaker),
        segments=lambda wc: per_sweep(f"{DERIVED}/{{speaker}}/segments/{{sweep}}.h5", wc.speaker),
    conda:
        "../envs/pipeline.yaml"
    log:
        "logs/{speaker}/normalise.log",
    threads: 1
    resources:
        mem_mb=2000,
        runtime=10,
    shell:
        "python -m pipeline normalise --parameters {params.parameters:q} --targets {params.targets:q}"
        " --segments {params.segments:q} --out {output:q} > {log:q} 2>&1"


rule pattern_db:
    input:
        # made from every sweep's targets: a changed sweep re-runs it through this file
        normalisation=f"{DERIVED}/{{speaker}}/normalisation.json",
    output:
        h5=f"{DERIVED}/{{speaker}}/pattern_db.h5",
        csv=f"{DERIVED}/{{speaker}}/pattern_db.csv",
    params:
        targets=lambda wc: per_sweep(f"{DERIVED}/{{speaker}}/targets/{{sweep}}.h5", wc.speaker),
    conda:
        "../envs/pipeline.yaml"
    log:
        "logs/{speaker}/pattern_db.log",
    threads: 1
    resources:
        mem_mb=2000,
        runtime=10,
    shell:
        "python -m pipeline pattern-db --speaker {wildcards.speaker:q} --targets {params.targets:q}"
        " --normalisation {input.normalisation:q} --out {output.h5:q} --csv {output.csv:q}"
        " > {log:q} 2>&1"
