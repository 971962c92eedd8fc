#!/bin/bash
# Stop the test cluster of tests/slurm/start-cluster.sh: its jobs, slurmd, slurmctld and its
# munged, each by the process id in its pid file under DIR (default /tmp/parallel_gut-slurm,
# or $PARALLEL_GUT_SLURM_DIR). No other process is touched. DIR's configuration, key and
# logs stay (the next start reuses the key and writes a new configuration).
set -uo pipefail
DIR=${PARALLEL_GUT_SLURM_DIR:-/tmp/parallel_gut-slurm}

stop() {   # stop PIDFILE: SIGTERM, then SIGKILL after 15 s
  local pid
  [ -s "$1" ] || return 0
  pid=$(cat "$1")
  if kill -0 "$pid" 2>/dev/null; then
    kill -TERM "$pid" 2>/dev/null
    for _ in $(seq 150); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
    kill -0 "$pid" 2>/dev/null && kill -KILL "$pid" 2>/dev/null
  fi
  rm -f "$1"
}

if [ -s "$DIR/slurmctld.pid" ] && kill -0 "$(cat "$DIR/slurmctld.pid")" 2>/dev/null; then
  SLURM_CONF=$DIR/slurm.conf timeout 20 scancel --quiet --full --user="$(id -un)" 2>/dev/null
  SLURM_CONF=$DIR/slurm.conf timeout 20 bash -c \
    'while [ -n "$(squeue -h -t R,CG -o %i 2>/dev/null)" ]; do sleep 0.5; done'
fi
stop "$DIR/slurmd.pid"
stop "$DIR/slurmctld.pid"
stop "$DIR/munge/munged.pid"
echo "stop-cluster: stopped the cluster of $DIR"
