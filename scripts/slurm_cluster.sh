#!/usr/bin/env bash
# A throwaway single-node SLURM on this machine (Debian slurm-wlm + munge), run as root.
#
#   scripts/slurm_cluster.sh start            start munged, slurmctld, slurmd; wait until up
#   scripts/slurm_cluster.sh stop             scancel all jobs, stop what `start` started
#   scripts/slurm_cluster.sh status           sinfo + squeue
#   scripts/slurm_cluster.sh run [--timeout S] -- CMD ARGS...
#                                             start, run CMD bounded by `timeout -k`, stop on
#                                             exit (also on error or Ctrl-C); exit code of CMD
#
# Only daemons this script started are stopped (by their PID files); an existing
# /etc/slurm/slurm.conf is backed up and restored. See docs/CLUSTER.md.
set -euo pipefail

STATE=${MASSY_SLURM_STATE:-/run/massy-slurm}
CONF=/etc/slurm/slurm.conf          # must be here: the plugin's job step strips SLURM_* vars
BACKUP=$CONF.massy-backup
PARTITION=${MASSY_SLURM_PARTITION:-massy}
DEF_MEM_PER_CPU=${MASSY_SLURM_DEF_MEM_PER_CPU:-1000}
MUNGE_PID=/run/munge/munged.pid

log() { echo "[slurm_cluster] $*" >&2; }
die() { log "error: $*"; exit 1; }

need_root() { [ "$(id -u)" = 0 ] || die "must run as root (starts daemons, writes $CONF)"; }
need_bins() {
    local b
    for b in munged munge unmunge mungekey slurmctld slurmd sinfo squeue scancel; do
        command -v "$b" >/dev/null || die "$b not found: apt-get install -y slurm-wlm munge"
    done
}

pid_alive() { [ -s "$1" ] && kill -0 "$(cat "$1")" 2>/dev/null; }

wait_for() {   # wait_for SECONDS DESCRIPTION CMD...
    local secs=$1 what=$2; shift 2
    local end=$((SECONDS + secs))
    until "$@" >/dev/null 2>&1; do
        [ $SECONDS -lt $end ] || { log "timed out after ${secs}s waiting for $what"; return 1; }
        sleep 0.2
    done
}

start_munge() {
    if munge -n 2>/dev/null | unmunge >/dev/null 2>&1; then
        log "munged already running; using it"
        return
    fi
    if [ ! -s /etc/munge/munge.key ]; then
        mkdir -p /etc/munge
        mungekey --create --keyfile=/etc/munge/munge.key
    fi
    chown munge:munge /etc/munge/munge.key && chmod 0400 /etc/munge/munge.key
    mkdir -p /run/munge /var/lib/munge /var/log/munge
    chown munge:munge /run/munge /var/lib/munge /var/log/munge
    chmod 0755 /run/munge
    runuser -u munge -- munged --pid-file="$MUNGE_PID"
    : >"$STATE/started.munged"
    wait_for 10 "munge -n | unmunge" sh -c 'munge -n | unmunge'
}

write_conf() {
    local host node
    host=$(hostname -s)
    # first line of `slurmd -C`: "NodeName=... CPUs=... RealMemory=..."
    node=$(slurmd -C | head -n 1)
    case "$node" in NodeName=*) ;; *) die "unexpected slurmd -C output: $node" ;; esac
    if [ -e "$CONF" ] && ! grep -q '^# massy-slurm' "$CONF"; then
        [ -e "$BACKUP" ] || cp -p "$CONF" "$BACKUP"
    fi
    mkdir -p /etc/slurm
    cat >"$CONF.tmp" <<EOF
# massy-slurm: written by scripts/slurm_cluster.sh; the original (if any) is $BACKUP
ClusterName=massy
SlurmctldHost=$host(127.0.0.1)
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
StateSaveLocation=$STATE/ctld
SlurmdSpoolDir=$STATE/d
SlurmctldPidFile=$STATE/slurmctld.pid
SlurmdPidFile=$STATE/slurmd.pid
SlurmctldLogFile=$STATE/slurmctld.log
SlurmdLogFile=$STATE/slurmd.log
SlurmctldPort=6817
SlurmdPort=6818
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
DefMemPerCPU=$DEF_MEM_PER_CPU
AccountingStorageType=accounting_storage/none
JobAcctGatherType=jobacct_gather/none
JobCompType=jobcomp/none
MinJobAge=600
ReturnToService=2
SchedulerType=sched/backfill
MpiDefault=none
$node NodeAddr=127.0.0.1 State=UNKNOWN
PartitionName=$PARTITION Nodes=$(echo "$node" | sed 's/^NodeName=\([^ ]*\).*/\1/') Default=YES MaxTime=INFINITE State=UP
EOF
    mv "$CONF.tmp" "$CONF"
}

cmd_start() {
    need_root; need_bins
    if pid_alive "$STATE/slurmctld.pid" || pid_alive "$STATE/slurmd.pid"; then
        die "already running (state in $STATE); run: $0 stop"
    fi
    mkdir -p "$STATE/ctld" "$STATE/d"
    rm -f "$STATE"/started.*
    start_munge
    write_conf
    slurmctld -i
    : >"$STATE/started.slurmctld"
    wait_for 15 "slurmctld" scontrol ping || { tail -n 20 "$STATE/slurmctld.log" >&2; return 1; }
    slurmd
    : >"$STATE/started.slurmd"
    # the node is usable once sinfo reports it idle (or mixed/allocated)
    wait_for 30 "node idle" sh -c "sinfo -h -N -o '%T' | grep -Eq '^(idle|mixed|allocated)'" \
        || { sinfo -N -l >&2; tail -n 20 "$STATE/slurmd.log" >&2; return 1; }
    log "up: partition $PARTITION, $(sinfo -h -N -o '%N %c CPUs %m MB')"
}

stop_pid() {   # stop_pid NAME PIDFILE
    local name=$1 pf=$2 pid i
    [ -e "$STATE/started.$name" ] || return 0
    if pid_alive "$pf"; then
        pid=$(cat "$pf")
        kill -TERM "$pid" 2>/dev/null || true
        for i in $(seq 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
        kill -0 "$pid" 2>/dev/null && kill -KILL "$pid" 2>/dev/null || true
    fi
    rm -f "$STATE/started.$name"
}

cmd_stop() {
    need_root
    if [ -e "$STATE/started.slurmctld" ] && pid_alive "$STATE/slurmctld.pid"; then
        scancel --full --quiet --partition="$PARTITION" 2>/dev/null || true
        # give the jobs a moment to go; slurmd kills what is left when it stops
        wait_for 10 "jobs cancelled" sh -c '[ -z "$(squeue -h -o %i)" ]' || true
    fi
    stop_pid slurmd "$STATE/slurmd.pid"
    stop_pid slurmctld "$STATE/slurmctld.pid"
    stop_pid munged "$MUNGE_PID"
    if [ -e "$CONF" ] && grep -q '^# massy-slurm' "$CONF"; then
        if [ -e "$BACKUP" ]; then mv -f "$BACKUP" "$CONF"; else rm -f "$CONF"; fi
    fi
    log "stopped"
}

cmd_status() {
    sinfo -N -l || true
    squeue || true
}

cmd_run() {
    local limit=${MASSY_SLURM_TIMEOUT:-1200}
    while [ $# -gt 0 ]; do
        case "$1" in
            --timeout) limit=$2; shift 2 ;;
            --) shift; break ;;
            *) break ;;
        esac
    done
    [ $# -gt 0 ] || die "run: no command given"
    trap 'cmd_stop' EXIT
    trap 'exit 130' INT TERM
    cmd_start
    local rc=0
    # snakemake traps SIGTERM and waits for its jobs: KILL it 30 s after the TERM
    timeout -k 30 "$limit" "$@" || rc=$?
    [ $rc -eq 124 ] && log "command timed out after ${limit}s"
    return $rc
}

case "${1:-}" in
    start) shift; cmd_start "$@" ;;
    stop) shift; cmd_stop "$@" ;;
    status) shift; cmd_status "$@" ;;
    run) shift; cmd_run "$@" ;;
    *) echo "usage: $0 start|stop|status|run [--timeout S] -- CMD..." >&2; exit 2 ;;
esac
