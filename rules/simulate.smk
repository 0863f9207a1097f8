# The virtual speaker: writes the demo corpus into its own raw folder (the only rule that
# writes under raw/). Its sweep list is known at parse time from the config.

if DEMO_MODE:

    rule simulate_demo:
        output:
            session=f"{DEMO['folder']}/{{speaker}}/session.yaml",
            truth=f"{DEMO['folder']}/{{speaker}}/ground_truth.h5",
        params:
            options=opts("demo"),
            folder=lambda wc, output: str(Path(output.session).parent),
        conda:
            "../envs/pipeline.yaml"
        log:
            f"logs/{{speaker}}/simulate.log",
        threads: 2
        resources:
            mem_mb=2000,
            runtime=30,
        shell:
            "python -m pipeline simulate --speaker {wildcards.speaker} --out {params.folder:q}"
            " --threads {threads} --options {params.options:q} > {log:q} 2>&1"
