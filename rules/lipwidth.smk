# The face-landmark model for lip width (seed 4.1); the per-sweep measurement is a step of
# rule `process_sweep` (rules/sweeps.smk).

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
