#!/bin/bash
# A one-node SLURM cluster on this machine, for testing the job templates (jobs/*.sbatch) on
# a real scheduler (tests/test_slurm.py). Needs root and Debian's `slurm-wlm` (slurmctld,
# slurmd, the client commands, the pmix plugin), `munge` and `libpmix-dev` (the pmix plugin
# loads the unversioned libpmix.so):
#   apt-get install -y slurm-wlm munge libpmix-dev   (or: make setup; APT_PKGS has them)
#
#   tests/slurm/start-cluster.sh        # prints SLURM_CONF=DIR/slurm.conf; then
#   export SLURM_CONF=/tmp/parallel_gut-slurm/slurm.conf   # (or: . DIR/env)
#   srun -n 2 hostname; sbatch ...; squeue
#   tests/slurm/stop-cluster.sh
#
# Everything lives in DIR (default /tmp/parallel_gut-slurm, or $PARALLEL_GUT_SLURM_DIR):
# slurm.conf, its own munge key and munged (socket DIR/munge/, so a system munge is left
# alone), the controller's state, the node's spool, the daemons' logs and pid files, and
# DIR/jobcomp.txt (one line per finished job: id, name, state, exit code; no accounting
# database is needed). The daemons are not systemd services: munged forks, slurmctld and
# slurmd run with -D under nohup in their own sessions. Ports 16817/16818 (not SLURM's
# 6817/6818, so a system SLURM on this host is not in the way; PARALLEL_GUT_SLURM_PORT sets
# the first).
#
# One node, `localhost`, with this machine's CPUs (nproc) and memory; partition `debug`;
# select/cons_tres by CPU (a job gets the CPUs it asks for); MpiDefault=pmix, so that
# `srun` starts OpenMPI ranks (Debian's OpenMPI 4.1 has SLURM and PMIx support); task/none
# and proctrack/linuxproc (no cgroups needed, works in a container). As on most clusters, a
# job requeued with `scontrol requeue` starts again only after the job credential's
# lifetime, 120 s (AuthInfo cred_expire).
#
# Idempotent: if the cluster of DIR answers already, it is reused. Exit status 0 when the
# cluster is up (its node idle, a 1-task pmix step ran), 3 when it cannot be started here
# (not root, packages missing, a daemon did not come up, srun cannot start a pmix step),
# with the reason on stderr -- the test skips on that.
set -uo pipefail
DIR=${PARALLEL_GUT_SLURM_DIR:-/tmp/parallel_gut-slurm}
PORT=${PARALLEL_GUT_SLURM_PORT:-16817}
CONF=$DIR/slurm.conf
HERE=$(cd "$(dirname "$0")" && pwd)

cannot() { echo "start-cluster: cannot start a SLURM cluster here: $*" >&2; exit 3; }
alive() { [ -s "$1" ] && kill -0 "$(cat "$1")" 2>/dev/null; }
node_state() { SLURM_CONF=$CONF timeout 10 sinfo -h -n localhost -o %T 2>/dev/null; }
up() { alive "$DIR/slurmctld.pid" && alive "$DIR/slurmd.pid" && alive "$DIR/munge/munged.pid" &&
       [[ "$(node_state)" =~ ^(idle|mixed|allocated|completing) ]]; }

if up; then
  echo "SLURM_CONF=$CONF"
  exit 0
fi

[ "$(id -u)" -eq 0 ] || cannot "needs root (SlurmUser=root), running as $(id -un)"
for tool in munged slurmctld slurmd sbatch srun scontrol sinfo; do
  command -v "$tool" >/dev/null || cannot "no $tool (apt-get install slurm-wlm munge)"
done
plugins=$(dirname "$(find /usr/lib /usr/lib64 -name mpi_pmix.so -path '*slurm*' 2>/dev/null |
                    head -1)")
[ "$plugins" != . ] || cannot "no SLURM pmix plugin (mpi_pmix.so)"

# Leftovers of an earlier cluster of DIR (some daemon died): end them by their pid files.
"$HERE/stop-cluster.sh" >/dev/null 2>&1
rm -rf "$DIR/state" "$DIR/spool"
mkdir -p "$DIR/munge" "$DIR/state" "$DIR/spool" "$DIR/log"
chmod 0755 "$DIR" "$DIR/munge"   # munged: the socket folder must be searchable

# munge: its own key and daemon.
key=$DIR/munge/munge.key
if [ ! -s "$key" ]; then
  if command -v mungekey >/dev/null; then
    mungekey --create --keyfile="$key" >/dev/null 2>&1
  else
    dd if=/dev/urandom of="$key" bs=1 count=1024 status=none
  fi
fi
chmod 0600 "$key"
munged --force --key-file="$key" --socket="$DIR/munge/munge.socket.2" \
  --pid-file="$DIR/munge/munged.pid" --log-file="$DIR/log/munged.log" \
  --seed-file="$DIR/munge/munged.seed" 2>>"$DIR/log/munged.log" ||
  cannot "munged did not start: $(tail -2 "$DIR/log/munged.log")"

cpus=$(nproc)
memory=$(awk '/^MemTotal/ {print int($2 / 1024 * 0.9)}' /proc/meminfo)
cat > "$CONF" <<EOF
# Written by tests/slurm/start-cluster.sh: a one-node test cluster on localhost.
ClusterName=pgtest
SlurmctldHost=localhost
SlurmctldPort=$PORT
SlurmdPort=$((PORT + 1))
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$DIR/munge/munge.socket.2
PluginDir=$plugins
StateSaveLocation=$DIR/state
SlurmdSpoolDir=$DIR/spool
SlurmctldPidFile=$DIR/slurmctld.pid
SlurmdPidFile=$DIR/slurmd.pid
SlurmctldLogFile=$DIR/log/slurmctld.log
SlurmdLogFile=$DIR/log/slurmd.log
SlurmdParameters=config_overrides
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
SchedulerType=sched/backfill
MpiDefault=pmix
ReturnToService=2
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/filetxt
JobCompLoc=$DIR/jobcomp.txt
MinJobAge=3600
KillWait=10
InactiveLimit=0
SlurmdTimeout=300
MailProg=/bin/true
PlugStackConfig=$DIR/plugstack.conf
NodeName=localhost NodeAddr=127.0.0.1 CPUs=$cpus RealMemory=$memory State=UNKNOWN
PartitionName=debug Nodes=localhost Default=YES MaxTime=INFINITE State=UP
EOF
: > "$DIR/plugstack.conf"
printf 'export SLURM_CONF=%s\n' "$CONF" > "$DIR/env"

export SLURM_CONF=$CONF
setsid nohup slurmctld -D -f "$CONF" >"$DIR/log/slurmctld.out" 2>&1 < /dev/null &
setsid nohup slurmd -D -N localhost -f "$CONF" >"$DIR/log/slurmd.out" 2>&1 < /dev/null &
for _ in $(seq 60); do
  up && break
  sleep 1
done
if ! up; then
  reason=$(tail -3 "$DIR/log/slurmctld.log" "$DIR/log/slurmd.log" "$DIR/log/slurmctld.out" \
           "$DIR/log/slurmd.out" 2>/dev/null | tr '\n' ' ')
  "$HERE/stop-cluster.sh" >/dev/null 2>&1
  cannot "the daemons did not come up within 60 s (node: '$(node_state)'): $reason"
fi
# srun's pmix plugin loads libpmix.so (unversioned: Debian's libpmix-dev) when a step starts.
if ! smoke=$(cd "$DIR" && timeout 60 srun -n 1 --mpi=pmix true 2>&1); then
  "$HERE/stop-cluster.sh" >/dev/null 2>&1
  cannot "srun --mpi=pmix fails (the pmix plugin needs libpmix.so: apt-get install" \
         "libpmix-dev): $(echo "$smoke" | tail -2 | tr '\n' ' ')"
fi
echo "SLURM_CONF=$CONF"
