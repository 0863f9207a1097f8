# Per sweep: raw files -> canonical sweep -> head-motion corrected sweep.


rule ingest:
    input:
        raw_inputs,
    output:
        f"{DERIVED}/{{speaker}}/ingest/{{sweep}}.h5",
    params:
        session=session_file,
    conda:
        "../envs/pipeline.yaml"
    log:
        "logs/{speaker}/ingest/{sweep}.log",
    threads: 1
    resources:
        mem_mb=500,
        runtime=5,
    shell:
        "python -m pipeline ingest --session {params.session:q} --sweep {wildcards.sweep:q}"
        " --out {output:q} > {log:q} 2>&1"


rule reference_frame:
    input:
        reference_inputs,
    output:
        f"{DERIVED}/{{speaker}}/reference.json",
    params:
        options=opts("headmotion"),
    conda:
        "../envs/pipeline.yaml"
    log:
        "logs/{speaker}/reference_frame.log",
    threads: 1
    resources:
        mem_mb=500,
        runtime=5,
    shell:
        "python -m pipeline headcorrect --reference-only --inputs {input:q} --out {output:q}"
        " --options {params.options:q} > {log:q} 2>&1"


rule headcorrect:
    input:
        sweep=f"{DERIVED}/{{speaker}}/ingest/{{sweep}}.h5",
        reference=f"{DERIVED}/{{speaker}}/reference.json",
    output:
        h5=f"{DERIVED}/{{speaker}}/headcorrect/{{sweep}}.h5",
        qc=f"{DERIVED}/{{speaker}}/headcorrect/{{sweep}}.qc.json",
    params:
        options=opts("headmotion"),
    conda:
        "../envs/pipeline.yaml"
    log:
        "logs/{speaker}/headcorrect/{sweep}.log",
    threads: 1
    resources:
        mem_mb=500,
        runtime=5,
    shell:
        "python -m pipeline headcorrect --sweep-file {input.sweep:q} --reference {input.reference:q}"
        " --out {output.h5:q} --qc {output.qc:q} --options {params.options:q} > {log:q} 2>&1"
