# Per sweep, one job: raw files -> canonical sweep (ingest) -> head-motion corrected sweep ->
# lip width from the video -> phone segments -> motion parameters (eq. 3a-e) -> target frames
# (seed 4.1) -> the lip-width QA figure. Seven steps of the package, each writing its own file,
# chained in one process (`--then`). One job per sweep instead of one per step: Snakemake's
# cost per job and per file is what the DAG build and every run pay (docs/WORKFLOW.md).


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


rule process_sweep:
    input:
        # raw files, video and labels; the session file is the reference's input
        sweep_inputs,
        reference=f"{DERIVED}/{{speaker}}/reference.json",
        model=MODEL_FILE,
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
        headmotion=opts("headmotion"),
        lipwidth=opts("lipwidth"),
        segments=opts("segments"),
        targets=opts("targets"),
    conda:
        "../envs/pipeline.yaml"
    log:
        "logs/{speaker}/sweeps/{sweep}.log",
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
        " --options {params.lipwidth:q}"
        " --then segment --session {params.session:q} --sweep {wildcards.sweep:q}"
        " --sweep-file {output.headcorrect:q} --ingested {output.ingest:q}"
        " --out {output.segments:q} --options {params.segments:q}"
        " --then parameters --session {params.session:q} --sweep {wildcards.sweep:q}"
        " --sweep-file {output.headcorrect:q} --lipwidth {output.lipwidth:q}"
        " --out {output.parameters:q}"
        " --then targets --parameters {output.parameters:q} --segments {output.segments:q}"
        " --out {output.targets:q} --options {params.targets:q}"
        " --then lipwidth-qa --session {params.session:q} --sweep {wildcards.sweep:q}"
        " --lipwidth {output.lipwidth:q} --targets {output.targets:q}"
        " --out {output.lipwidth_qa:q} > {log:q} 2>&1"
