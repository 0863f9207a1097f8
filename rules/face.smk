# MASSY's face module (seed 2.5): the speaker's face model (neutral shape and six displacers,
# frontal from the video's face mesh, midsagittal from the coils) and its demo videos.
# Their input functions are in rules/common.smk (section "face module").

rule face_model:
    input:
        normalisation=f"{DERIVED}/{{speaker}}/normalisation.json",
    output:
        f"{DERIVED}/{{speaker}}/face_model.h5",
    params:
        files=face_model_files,
    conda:
        "../envs/pipeline.yaml"
    log:
        "logs/{speaker}/face_model.log",
    threads: 1
    resources:
        mem_mb=2000,
        runtime=10,
    shell:
        "python -m pipeline face-model --speaker {wildcards.speaker:q}"
        " --parameters {params.files[parameters]:q} --lipwidth {params.files[lipwidth]:q}"
        " --headcorrect {params.files[headcorrect]:q} --normalisation {input.normalisation:q}"
        " --out {output:q} > {log:q} 2>&1"


rule face_demo:
    input:
        face=f"{DERIVED}/{{speaker}}/face_model.h5",
        db=f"{DERIVED}/{{speaker}}/pattern_db.h5",
        dominance=f"{DERIVED}/{{speaker}}/models/dominance.h5",
        normalisation=f"{DERIVED}/{{speaker}}/normalisation.json",
    output:
        # the videos are written beside it and listed in it
        f"{REPORTS}/face/{{speaker}}/face_demo.json",
    params:
        files=face_demo_files,
        session=session_file,
        options=opts("face", "synthesis"),
    conda:
        "../envs/pipeline.yaml"
    log:
        "logs/{speaker}/face_demo.log",
    threads: 1
    resources:
        mem_mb=1000,
        runtime=10,
    shell:
        "python -m pipeline face-demo --speaker {wildcards.speaker:q} --face {input.face:q}"
        " --db {input.db:q} --dominance {input.dominance:q}"
        " --normalisation {input.normalisation:q} --session {params.session:q}"
        # "=": an empty value (no pattern sweep to compare) stays an argument
        " --sweep={params.files[sweep]:q} --segments={params.files[segments]:q}"
        " --parameters={params.files[parameters]:q} --out {output:q}"
        " --options {params.options:q} > {log:q} 2>&1"
