# Lip width from the speaker video (seed 4.1): the landmark model, then per sweep.

MODEL_FILE = "resources/face_landmark.tflite"


rule fetch_face_model:
    output:
        MODEL_FILE,
    conda:
        "../envs/pipeline.yaml"
    log:
        "logs/fetch_face_model.log",
    threads: 1
    resources:
        mem_mb=500,
        runtime=10,
    shell:
        "python -m pipeline fetch-model --out {output:q} > {log:q} 2>&1"


rule lipwidth:
    input:
        video=video_input,
        sweep=f"{DERIVED}/{{speaker}}/headcorrect/{{sweep}}.h5",
        model=MODEL_FILE,
    output:
        f"{DERIVED}/{{speaker}}/lipwidth/{{sweep}}.h5",
    params:
        session=session_file,
        options=opts("lipwidth"),
    conda:
        "../envs/pipeline.yaml"
    log:
        "logs/{speaker}/lipwidth/{sweep}.log",
    threads: 1
    resources:
        mem_mb=1000,
        runtime=10,
    shell:
        "python -m pipeline lipwidth --session {params.session:q} --sweep {wildcards.sweep:q}"
        " --sweep-file {input.sweep:q} --model {input.model:q} --out {output:q}"
        " --options {params.options:q} > {log:q} 2>&1"

