# Per speaker, the cross-sweep consistency of its session (every sweep's raw files against
# the others', docs/CONSISTENCY.md) and the reference frame. Then per sweep, one job: raw
# files -> canonical sweep (ingest) -> head-motion corrected sweep -> lip width from the video
# -> phone segments -> motion parameters (eq. 3a-e) -> target frames (seed 4.1) -> the
# lip-width QA figure: `python -m pipeline process-sweep` runs the stages in order, each
# writing its own file. One job per sweep instead of one per stage: Snakemake's
# cost per job and per file is what the DAG build and every run pay (docs/WORKFLOW.md).


rule consistency:
    input:
        # every sweep's raw files and video: each sweep is compared with the others
        session_inputs,
    output:
        f"{DERIVED}/{{speaker}}/consistency.json",
    params:
        session=session_file,
        options=opts("consistency"),
    conda:
        "../envs/pipeline.yaml"
    log:
        "logs/{speaker}/consistency.log",
    threads: 1
    resources:
        mem_mb=1000,
        runtime=10,
    shell:
        "python -m pipeline consistency --session {params.session:q} --out {output:q}"
        " --options {params.options:q} > {log:q} 2>&1"


rule reference_frame:
    input:
        reference_inputs,
        consistency=f"{DERIVED}/{{speaker}}/consistency.json",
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
        "python -m pipeline reference-frame --session {params.session:q}"
        " --sweeps {params.sweeps:q} --consistency {input.consistency:q} --out {output:q}"
        " --options {params.options:q} > {log:q} 2>&1"


rule calibrate:
    input:
        calibration_inputs,
    output:
        f"{DERIVED}/{{speaker}}/calibration.json",
    params:
        session=session_file,
        reference=f"{DERIVED}/{{speaker}}/reference.json",
        headmotion=opts("headmotion"),
        segments=opts("segments"),
    conda:
        "../envs/pipeline.yaml"
    log:
        "logs/{speaker}/calibrate.log",
    threads: 1
    resources:
        mem_mb=1000,
        runtime=10,
    shell:
        "python -m pipeline calibrate --session {params.session:q}"
        " --reference {params.reference:q} --out {output:q}"
        " --options {params.headmotion:q} --segments-options {params.segments:q} > {log:q} 2>&1"


rule process_sweep:
    input:
        # raw files, video, labels and phone set; the session file is the reference's input
        sweep_inputs,
        # the consistency verdicts come through the reference, whose job reads them: an
        # input made by the consistency job would cost each sweep's DAG step a scan of that
        # job's inputs (every sweep's raw files), quadratic in the sweeps (docs/WORKFLOW.md)
        reference=f"{DERIVED}/{{speaker}}/reference.json",
        calibration=f"{DERIVED}/{{speaker}}/calibration.json",
        model=face_model,
    wildcard_constraints:
        sweep=PER_SWEEP_JOB_IDS,  # none in batches (rules/batches.smk)
    output:
        ingest=f"{DERIVED}/{{speaker}}/ingest/{{sweep}}.h5",
        headcorrect=f"{DERIVED}/{{speaker}}/headcorrect/{{sweep}}.h5",
        lipwidth=f"{DERIVED}/{{speaker}}/lipwidth/{{sweep}}.h5",
        segments=f"{DERIVED}/{{speaker}}/segments/{{sweep}}.h5",
        parameters=f"{DERIVED}/{{speaker}}/parameters/{{sweep}}.h5",
        targets=f"{DERIVED}/{{speaker}}/targets/{{sweep}}.h5",
        lipwidth_qa=report(
            f"{REPORTS}/qa/{{speaker}}/lipwidth/{{sweep}}.png",
            caption="../report/lipwidth_qa.rst",
            category="Lip width",
            subcategory="{speaker}",
        ),
    params:
        session=session_file,
        consistency=f"{DERIVED}/{{speaker}}/consistency.json",
        model=MODEL_FILE,
        options=opts("headmotion", "lipwidth", "segments", "targets"),
    conda:
        "../envs/pipeline.yaml"
    log:
        "logs/{speaker}/sweeps/{sweep}.log",
    threads: 1
    resources:
        mem_mb=1000,
        runtime=10,
    shell:
        "python -m pipeline process-sweep --session {params.session:q} --sweep {wildcards.sweep:q}"
        " --consistency {params.consistency:q} --reference {input.reference:q} --model {params.model:q} --ingest {output.ingest:q}"
        " --headcorrect {output.headcorrect:q} --lipwidth {output.lipwidth:q}"
        " --segments {output.segments:q} --parameters {output.parameters:q}"
        " --calibration {input.calibration:q} --targets {output.targets:q} --lipwidth-qa {output.lipwidth_qa:q}"
        " --options {params.options:q} > {log:q} 2>&1"
