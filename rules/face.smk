# MASSY's face module (seed 2.5): the speaker's face model (neutral shape and six displacers,
# frontal from the video's face mesh, midsagittal from the coils) and its demo videos.
# The input functions of these rules are here, beside them, and not in common.smk: they
# belong to this stage alone.

FACE = config["face"]


def face_compare_sweep(speaker):
    """The pattern sweep shown beside its animation: config face.compare_sweep when the
    speaker has it, else the first pattern sweep of the sheet ("" when there is none)."""
    rows = SESSIONS[speaker][2]
    pattern = [r["sweep"] for r in rows if r["kind"] == "pattern"]
    if FACE["compare_sweep"] in pattern:
        return FACE["compare_sweep"]
    return pattern[0] if pattern else ""


@input_function
def face_model_files(wc):
    # every sweep's files come from its one job, upstream of the normalisation
    return {st: per_sweep(f"{DERIVED}/{{speaker}}/{st}/{{sweep}}.h5", wc.speaker)
            for st in ("parameters", "lipwidth", "headcorrect")}


@input_function
def face_demo_files(wc):
    sw = face_compare_sweep(wc.speaker)
    d = f"{DERIVED}/{wc.speaker}"
    return {"sweep": sw, "segments": f"{d}/segments/{sw}.h5" if sw else "",
            "parameters": f"{d}/parameters/{sw}.h5" if sw else ""}


def face_outputs():
    """The face rules' files per speaker (for rule all and the report), none when disabled."""
    if not FACE["enabled"]:
        return []
    return [f"{REPORTS}/face/{s}/face_demo.json" for s in SPEAKERS]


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
