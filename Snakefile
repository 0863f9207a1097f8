# MASSY articulation pipeline: EMA sweeps and video -> pattern database -> dominance model.
# This file is the table of contents; each stage's rules are in rules/<stage>.smk and the
# work is done by `python -m pipeline <step>` (see pipeline/cli.py).

from snakemake.utils import min_version

min_version("9.0")


configfile: "config/config.yaml"


report: "report/workflow.rst"


include: "rules/common.smk"
include: "rules/simulate.smk"
include: "rules/lipwidth.smk"
include: "rules/sweeps.smk"
include: "rules/batches.smk"
include: "rules/patterns.smk"
include: "rules/models.smk"
include: "rules/tokens.smk"
include: "rules/face.smk"
include: "rules/viewer.smk"
include: "rules/report.smk"


onstart:
    start_job_server()


onsuccess:
    stop_job_server()


onerror:
    stop_job_server()


rule all:
    input:
        final_outputs(),
    default_target: True
