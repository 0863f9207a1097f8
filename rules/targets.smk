# Per sweep: phone segments, motion parameters (eq. 3a-e), target frames (seed 4.1).


rule segment:
    input:
        labels=labels_input,
        sweep=f"{DERIVED}/{{speaker}}/headcorrect/{{sweep}}.h5",
        ingested=f"{DERIVED}/{{speaker}}/ingest/{{sweep}}.h5",
    output:
        f"{DERIVED}/{{speaker}}/segments/{{sweep}}.h5",
    params:
        session=session_file,
        options=lambda wc: opts("segments"),
    conda:
        "../envs/pipeline.yaml"
    log:
        "logs/{speaker}/segment/{sweep}.log",
    threads: 1
    resources:
        mem_mb=500,
        runtime=5,
    shell:
        "python -m pipeline segment --session {params.session:q} --sweep {wildcards.sweep:q}"
        " --sweep-file {input.sweep:q} --ingested {input.ingested:q} --out {output:q}"
        " --options {params.options:q} > {log:q} 2>&1"


rule parameters:
    input:
        sweep=f"{DERIVED}/{{speaker}}/headcorrect/{{sweep}}.h5",
        lipwidth=f"{DERIVED}/{{speaker}}/lipwidth/{{sweep}}.h5",
    output:
        f"{DERIVED}/{{speaker}}/parameters/{{sweep}}.h5",
    params:
        session=session_file,
    conda:
        "../envs/pipeline.yaml"
    log:
        "logs/{speaker}/parameters/{sweep}.log",
    threads: 1
    resources:
        mem_mb=500,
        runtime=5,
    shell:
        "python -m pipeline parameters --session {params.session:q} --sweep {wildcards.sweep:q}"
        " --sweep-file {input.sweep:q} --lipwidth {input.lipwidth:q} --out {output:q}"
        " > {log:q} 2>&1"


rule targets:
    input:
        parameters=f"{DERIVED}/{{speaker}}/parameters/{{sweep}}.h5",
        segments=f"{DERIVED}/{{speaker}}/segments/{{sweep}}.h5",
    output:
        f"{DERIVED}/{{speaker}}/targets/{{sweep}}.h5",
    params:
        options=lambda wc: opts("targets"),
    conda:
        "../envs/pipeline.yaml"
    log:
        "logs/{speaker}/targets/{sweep}.log",
    threads: 1
    resources:
        mem_mb=500,
        runtime=5,
    shell:
        "python -m pipeline targets --parameters {input.parameters:q} --segments {input.segments:q}"
        " --out {output:q} --options {params.options:q} > {log:q} 2>&1"
