#!/usr/bin/env bash
# Run the workflow on the tiny fixture twice from one snapshot of the project -- once locally,
# once through snakemake-executor-plugin-slurm on a throwaway single-node SLURM -- and check
# that both give the same outputs. Run as root (it starts the SLURM daemons).
#
#   scripts/run_on_slurm.sh [--work DIR] [--timeout SECONDS] [--skip-local]
#
# --work DIR      work here and keep it (default: a temporary folder, removed on success)
# --timeout S     bound on the SLURM run (default 1500); the daemons are stopped on any exit
# --skip-local    only the SLURM run (no comparison)
# Prints the timings and the comparison; exit 0 only when the outputs agree. See docs/CLUSTER.md.
set -euo pipefail

HERE=$(cd "$(dirname "$0")" && pwd)
ROOT=$(cd "$HERE/.." && pwd)
WORK=""
LIMIT=${MASSY_SLURM_TIMEOUT:-1500}
SKIP_LOCAL=0
while [ $# -gt 0 ]; do
    case "$1" in
        --work) WORK=$2; shift 2 ;;
        --timeout) LIMIT=$2; shift 2 ;;
        --skip-local) SKIP_LOCAL=1; shift ;;
        *) echo "usage: $0 [--work DIR] [--timeout S] [--skip-local]" >&2; exit 2 ;;
    esac
done
KEEP=1
if [ -z "$WORK" ]; then WORK=$(mktemp -d /tmp/massy-slurm-XXXXXX); KEEP=0; fi
mkdir -p "$WORK"
PY=${PYTHON:-python}
SNAKEMAKE=${SNAKEMAKE:-$PY -m snakemake}

# one snapshot of the tracked (and new, not ignored) files + the fetched face model
snapshot() {
    mkdir -p "$1"
    (cd "$ROOT" && git ls-files -co --exclude-standard -z \
        | tar --null -T - --ignore-failed-read -cf -) | tar -xf - -C "$1"
    [ -d "$ROOT/resources" ] && cp -r "$ROOT/resources" "$1/"
    cp "$ROOT/.test/config_tiny/config.yaml" "$1/fixture.yaml"
}
snapshot "$WORK/local"
snapshot "$WORK/slurm"
# the two copies must be the same code: a colleague may commit between the two snapshots
if ! diff -rq -x derived -x reports -x logs -x .snakemake "$WORK/local" "$WORK/slurm" >/dev/null; then
    rm -rf "$WORK/slurm"; cp -a "$WORK/local" "$WORK/slurm"
fi

t_local=""
if [ $SKIP_LOCAL = 0 ]; then
    t0=$(date +%s%N)
    (cd "$WORK/local" && $SNAKEMAKE --configfile fixture.yaml --cores 2 all >run.log 2>&1) \
        || { tail -n 40 "$WORK/local/run.log" >&2; echo "local run failed (log $WORK/local/run.log)" >&2; exit 1; }
    t_local=$(( ($(date +%s%N) - t0) / 1000000 ))
fi

t0=$(date +%s%N)
rc=0
(cd "$WORK/slurm" && "$HERE/slurm_cluster.sh" run --timeout "$LIMIT" -- \
    $SNAKEMAKE --configfile fixture.yaml --profile profiles/slurm all >run.log 2>&1) || rc=$?
t_slurm=$(( ($(date +%s%N) - t0) / 1000000 ))
n_sbatch=$(grep -c "has been submitted with SLURM jobid" "$WORK/slurm/run.log" || true)
if [ $rc != 0 ]; then
    tail -n 40 "$WORK/slurm/run.log" >&2
    echo "SLURM run failed (exit $rc; log $WORK/slurm/run.log)" >&2
    exit 1
fi

echo "cores: $(nproc); load average: $(cut -d' ' -f1-3 /proc/loadavg)"
ms() { printf '%d.%d' $(($1 / 1000)) $((($1 % 1000) / 100)); }
[ -n "$t_local" ] && echo "local run: $(ms "$t_local") s"
echo "SLURM run: $(ms "$t_slurm") s ($n_sbatch SLURM jobs; daemons started and stopped by the script)"
[ $SKIP_LOCAL = 1 ] && exit 0

rc=0
$PY "$ROOT/tests/helpers/compare_outputs.py" "$WORK/local/derived" "$WORK/slurm/derived" \
    --json "$WORK/compare.json" || rc=$?
for f in reports/index.html; do
    [ -s "$WORK/slurm/$f" ] || { echo "missing in the SLURM run: $f" >&2; rc=1; }
done
n_qa_l=$(find "$WORK/local/reports/qa" -name '*.png' | wc -l)
n_qa_s=$(find "$WORK/slurm/reports/qa" -name '*.png' | wc -l)
echo "QA plots: local $n_qa_l, SLURM $n_qa_s"
[ "$n_qa_l" = "$n_qa_s" ] || rc=1
if [ $rc = 0 ] && [ $KEEP = 0 ]; then rm -rf "$WORK"; else echo "work folder: $WORK"; fi
exit $rc
