# Per sweep, one job: raw files -> canonical sweep (ingest) -> head-motion corrected sweep ->
# lip width from the video. Three steps of the package, each writing its own file, chained in
# one process (`--then`): ingest and head correction take milliseconds, and a change to
# either already re-measured the lip width, which reads the corrected sweep (docs/WORKFLOW.md).


rule reference_frame:
    input:
        reference_inputs,
    output:
        f"{DERIVED}/{{speaker}}/reference.json",
    params:
        session=session_file,
        sweeps=reference_sweeps,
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
        "python -m pipeline headcorrect --reference-only --session {params.session:q}"
        " --sweeps {params.sweeps:q} --out {output:q} --options {params.options:q} > {log:q} 2>&1"


rule measure:
    input:
        unpack(measure_inputs),
        reference=f"{DERIVED}/{{speaker}}/reference.json",
        model=MODEL_FILE,
    output:
        ingest=f"{DERIVED}/{{speaker}}/ingest/{{sweep}}.h5",
        headcorrect=f"{DERIVED}/{{speaker}}/headcorrect/{{sweep}}.h5",
        lipwidth=f"{DERIVED}/{{speaker}}/lipwidth/{{sweep}}.h5",
    params:
        session=session_file,
        headmotion=opts("headmotion"),
        lipwidth=opts("lipwidth"),
    conda:
        "../envs/pipeline.yaml"
    log:
        "logs/{speaker}/measure/{sweep}.log",
    threads: 1
    resources:
        mem_mb=1000,
        runtime=10,
    shell:
        "python -m pipeline ingest --session {params.session:q} --sweep {wildcards.sweep:q}"
        " --out {output.ingest:q}"
        " --then headcorrect --sweep-file {output.ingest:q} --reference {input.reference:q}"
        " --out {output.headcorrect:q} --options {params.headmotion:q}"
        " --then lipwidth --session {params.session:q} --sweep {wildcards.sweep:q}"
        " --sweep-file {output.headcorrect:q} --model {input.model:q} --out {output.lipwidth:q}"
        " --options {params.lipwidth:q} > {log:q} 2>&1"
