# Per sweep, one job: phone segments -> motion parameters (eq. 3a-e) -> target frames
# (seed 4.1) -> the lip-width QA figure. Four steps of the package, each reading and writing
# its own files, chained in one process (`--then`): they take milliseconds each, and one job
# instead of four saves Snakemake's per-job cost (docs/WORKFLOW.md).


rule targets:
    input:
        labels=labels_input,
        # the measure job's last output; its ingested and corrected sweeps (params) come with
        # it: one input per upstream job keeps the DAG cheap (docs/WORKFLOW.md)
        lipwidth=f"{DERIVED}/{{speaker}}/lipwidth/{{sweep}}.h5",
    output:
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
        sweep=f"{DERIVED}/{{speaker}}/headcorrect/{{sweep}}.h5",
        ingested=f"{DERIVED}/{{speaker}}/ingest/{{sweep}}.h5",
        segments=opts("segments"),
        targets=opts("targets"),
    conda:
        "../envs/pipeline.yaml"
    log:
        "logs/{speaker}/targets/{sweep}.log",
    threads: 1
    resources:
        mem_mb=500,
        runtime=5,
    shell:
        "python -m pipeline segment --session {params.session:q} --sweep {wildcards.sweep:q}"
        " --sweep-file {params.sweep:q} --ingested {params.ingested:q}"
        " --out {output.segments:q} --options {params.segments:q}"
        " --then parameters --session {params.session:q} --sweep {wildcards.sweep:q}"
        " --sweep-file {params.sweep:q} --lipwidth {input.lipwidth:q} --out {output.parameters:q}"
        " --then targets --parameters {output.parameters:q} --segments {output.segments:q}"
        " --out {output.targets:q} --options {params.targets:q}"
        " --then lipwidth-qa --session {params.session:q} --sweep {wildcards.sweep:q}"
        " --lipwidth {input.lipwidth:q} --targets {output.targets:q} --out {output.lipwidth_qa:q}"
        " > {log:q} 2>&1"
