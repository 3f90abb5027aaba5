#!/bin/bash
# A private single-node Slurm cluster for the tests, without systemd (../shared/FACTS.md):
#   tests/slurm/cluster.sh start DIR   installs slurm-wlm + munge if missing, starts munged,
#                                      slurmctld and slurmd with everything under DIR, and
#                                      prints the SLURM_CONF to export
#   tests/slurm/cluster.sh stop DIR    cancels every job, waits for the queue to empty, stops
#                                      the daemons and removes DIR
# Needs root (as the test machine and CI run). Ports 6817/6818 are fixed: one cluster at a time.
set -euo pipefail
cmd=${1:?start|stop} dir=${2:?DIR}
case $cmd in
start)
    if ! command -v slurmctld > /dev/null || ! command -v munged > /dev/null; then
        DEBIAN_FRONTEND=noninteractive apt-get install -y -q slurm-wlm munge > "$dir.apt.log" 2>&1 \
            || { cat "$dir.apt.log" >&2; rm -f "$dir.apt.log"; exit 1; }
        rm -f "$dir.apt.log"
    fi
    mkdir -p "$dir"/{munge,spool/ctld,spool/d,log}
    chmod 0711 "$dir/munge"
    chown munge:munge "$dir/munge"
    mungekey --create --keyfile="$dir/munge/munge.key" --force > /dev/null
    chown munge:munge "$dir/munge/munge.key"
    chmod 0400 "$dir/munge/munge.key"
    node=$(hostname -s)
    cat > "$dir/slurm.conf" <<CONF
ClusterName=emslevtest
SlurmctldHost=$node(127.0.0.1)
AuthType=auth/munge
AuthInfo=socket=$dir/munge/munge.socket.2
CredType=cred/munge
SlurmUser=root
SlurmdUser=root
StateSaveLocation=$dir/spool/ctld
SlurmdSpoolDir=$dir/spool/d
SlurmctldPidFile=$dir/slurmctld.pid
SlurmdPidFile=$dir/slurmd.pid
SlurmctldLogFile=$dir/log/slurmctld.log
SlurmdLogFile=$dir/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
SchedulerParameters=batch_sched_delay=0,sched_min_interval=0
MinJobAge=300
ReturnToService=2
NodeName=$node NodeAddr=127.0.0.1 CPUs=$(nproc) State=UNKNOWN
PartitionName=test Nodes=$node Default=YES MaxTime=INFINITE State=UP
CONF
    setsid setpriv --reuid=munge --regid=munge --clear-groups \
        /usr/sbin/munged --key-file="$dir/munge/munge.key" --socket="$dir/munge/munge.socket.2" \
        --pid-file="$dir/munge/munged.pid" --log-file="$dir/munge/munged.log" \
        --seed-file="$dir/munge/munged.seed" -F > /dev/null 2>&1 < /dev/null &
    echo $! > "$dir/munged.pid"
    for _ in $(seq 100); do [ -S "$dir/munge/munge.socket.2" ] && break; sleep 0.05; done
    export SLURM_CONF=$dir/slurm.conf
    setsid /usr/sbin/slurmctld -D -f "$SLURM_CONF" > "$dir/log/slurmctld.out" 2>&1 < /dev/null &
    echo $! > "$dir/slurmctld.daemon.pid"
    setsid /usr/sbin/slurmd -D -N "$node" -f "$SLURM_CONF" > "$dir/log/slurmd.out" 2>&1 < /dev/null &
    echo $! > "$dir/slurmd.daemon.pid"
    for _ in $(seq 200); do
        if sinfo -h -o %t 2> /dev/null | grep -qE '^(idle|mix|alloc)'; then
            echo "SLURM_CONF=$SLURM_CONF"
            exit 0
        fi
        sleep 0.1
    done
    echo "slurm did not come up; logs:" >&2
    tail -n 20 "$dir"/log/* "$dir"/munge/munged.log >&2 || true
    exit 1
    ;;
stop)
    export SLURM_CONF=$dir/slurm.conf
    if [ -f "$SLURM_CONF" ]; then
        scancel --full --quiet --user=root 2> /dev/null || true
        for _ in $(seq 100); do
            [ -z "$(squeue -h 2> /dev/null)" ] && break
            sleep 0.1
        done
    fi
    for p in slurmd.daemon slurmctld.daemon munged; do
        if [ -f "$dir/$p.pid" ]; then
            kill "$(cat "$dir/$p.pid")" 2> /dev/null || true
        fi
    done
    for p in slurmd.daemon slurmctld.daemon munged; do
        if [ -f "$dir/$p.pid" ]; then
            pid=$(cat "$dir/$p.pid")
            for _ in $(seq 50); do kill -0 "$pid" 2> /dev/null || break; sleep 0.1; done
            kill -9 "$pid" 2> /dev/null || true
        fi
    done
    rm -rf "$dir"
    ;;
*)
    echo "usage: $0 start|stop DIR" >&2
    exit 2
    ;;
esac
