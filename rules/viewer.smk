# The interactive sweep viewer per speaker (reports/viewer/<speaker>/index.html): the page and
# one data file per sweep, from the per-sweep outputs and the raw video. One job per speaker,
# not per sweep: Snakemake's cost per job and per file is what every DAG build pays
# (docs/WORKFLOW.md). So the page is the one declared output; the data files beside it
# (data/<sweep>.js) are the step's own, and it rebuilds only those whose inputs changed
# (data/sources.json): one changed sweep costs this job one sweep, not the speaker.


rule viewer:
    input:
        # every sweep's job, one file each (the step reads the sweeps' files by their layout)
        sweeps=sweep_jobs,
    output:
        f"{REPORTS}/viewer/{{speaker}}/index.html",
    params:
        session=session_file,
        derived=DERIVED,
        folder=f"{REPORTS}/viewer/{{speaker}}",
    conda:
        "../envs/pipeline.yaml"
    log:
        "logs/{speaker}/viewer.log",
    threads: 2
    resources:
        mem_mb=1500,
        runtime=10,
    shell:
        "python -m pipeline viewer --session {params.session:q} --derived {params.derived:q}"
        " --out {params.folder:q} --threads {threads} > {log:q} 2>&1"
