#!/usr/bin/env bash
# A single-node SLURM on this (Debian) machine, for tests/test_slurm_e2e.py: `make slurm`.
#
# Installs slurm-wlm and munge (apt, as root), writes /etc/slurm/slurm.conf for one node
# (this host, on 127.0.0.1) in one partition, and starts munged, slurmctld and slurmd as
# plain daemons (no systemd: it works in a container). The configuration is cgroup-free:
# processes are tracked by parent (proctrack/linuxproc), no task confinement, no job
# accounting, no slurmdbd -- enough for sbatch, squeue, scancel and time limits.
#
# Idempotent: when `scontrol ping` already answers, it only prints the state.
# Environment:
#   SLURM_CPUS       CPUs the node advertises (default: max(4, nproc); more than the cores,
#                    so that a few one-core worker jobs can run at once on a small machine)
#   SLURM_MEMORY_MB  memory the node advertises, MB (default: 3/4 of the machine's)
#   SLURM_PARTITION  partition name (default: debug)
#   SLURM_DOWN=1     stop the daemons this script started, and exit
set -euo pipefail

if [[ $(id -u) -ne 0 ]]; then
    echo "slurm_up.sh: run as root (it installs packages and starts daemons)" >&2
    exit 2
fi

PARTITION=${SLURM_PARTITION:-debug}
NODE=$(hostname -s)
CONF=/etc/slurm/slurm.conf
LOG=/var/log/slurm

if [[ ${SLURM_DOWN:-0} == 1 ]]; then
    for pidfile in /run/slurmd.pid /run/slurmctld.pid /run/munge/munged.pid; do
        [[ -f $pidfile ]] && kill "$(cat "$pidfile")" 2>/dev/null || true
    done
    echo "slurm_up.sh: daemons stopped"
    exit 0
fi

if command -v scontrol >/dev/null && scontrol ping 2>/dev/null | grep -q UP && pgrep -x slurmd >/dev/null; then
    echo "slurm_up.sh: SLURM already up"
    sinfo
    exit 0
fi

if ! command -v slurmctld >/dev/null || ! command -v munged >/dev/null; then
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    apt-get install -y -qq --no-install-recommends slurm-wlm munge >/dev/null
fi

NCPU=$(nproc)
CPUS=${SLURM_CPUS:-$(( NCPU > 4 ? NCPU : 4 ))}
MEM_MB=${SLURM_MEMORY_MB:-$(( $(awk '/MemTotal/ {print $2}' /proc/meminfo) * 3 / 4 / 1024 ))}

mkdir -p /etc/slurm /var/spool/slurmctld /var/spool/slurmd "$LOG" /run/munge
cat > "$CONF" <<CONF
# written by scripts/slurm_up.sh: one node, one partition, no cgroups, no accounting
ClusterName=rheodem-test
SlurmctldHost=${NODE}(127.0.0.1)
SlurmUser=root
AuthType=auth/munge
CredType=cred/munge
MpiDefault=none
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
# the node advertises more CPUs than it has (config_overrides): worker jobs are one core each
SlurmdParameters=config_overrides
ReturnToService=2
SlurmctldPidFile=/run/slurmctld.pid
SlurmdPidFile=/run/slurmd.pid
StateSaveLocation=/var/spool/slurmctld
SlurmdSpoolDir=/var/spool/slurmd
SlurmctldLogFile=${LOG}/slurmctld.log
SlurmdLogFile=${LOG}/slurmd.log
# time limits and pre-emption signals: checked often, SIGKILL 10 s after the SIGTERM
KillWait=10
OverTimeLimit=0
MinJobAge=600
SchedulerParameters=sched_interval=5
NodeName=${NODE} NodeAddr=127.0.0.1 CPUs=${CPUS} RealMemory=${MEM_MB} State=UNKNOWN
PartitionName=${PARTITION} Nodes=${NODE} Default=YES MaxTime=INFINITE State=UP
CONF
# no cgroup.conf: nothing above uses cgroups (slurm 22.05 knows no CgroupPlugin=disabled; the
# autodetected plugin is loaded by slurmd but confines nothing)

chown munge:munge /run/munge
chmod 0755 /run/munge
if [[ ! -s /etc/munge/munge.key ]]; then
    mungekey --create --keyfile /etc/munge/munge.key
    chown munge:munge /etc/munge/munge.key
    chmod 0400 /etc/munge/munge.key
fi
if ! munge -n 2>/dev/null | unmunge >/dev/null 2>&1; then
    runuser -u munge -- /usr/sbin/munged
    for _ in $(seq 50); do munge -n 2>/dev/null | unmunge >/dev/null 2>&1 && break; sleep 0.1; done
fi

pgrep -x slurmctld >/dev/null || slurmctld
pgrep -x slurmd >/dev/null || slurmd
for _ in $(seq 100); do
    if scontrol ping 2>/dev/null | grep -q UP && sinfo -h -o %T 2>/dev/null | grep -qv -e down -e unk; then
        break
    fi
    sleep 0.2
done
scontrol update nodename="$NODE" state=resume 2>/dev/null || true
scontrol ping
sinfo
