# Used by plain `snakemake all` (Snakemake reads profiles/default automatically).
cores: 2
scheduler: greedy
rerun-incomplete: true
show-failed-logs: true
keep-going: true
printshellcmds: false
