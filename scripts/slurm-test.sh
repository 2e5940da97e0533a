#!/usr/bin/env bash
# `contrairl-gpu sweep --slurm` against a real single-node Slurm: installs Debian's slurm-wlm
# and munge when missing, starts a private munged, slurmctld and slurmd for this host (own
# socket, ports and state directory, so nothing else on the machine is touched), submits a
# 2-task array of tiny Swimmer runs, waits for both, checks both run directories, and stops the
# daemons. On failure it prints the daemons' logs. Usage: scripts/slurm-test.sh [BINARY]
# (default the debug binary `cargo test` builds, under $CARGO_TARGET_DIR or target/).
set -euo pipefail
cd "$(dirname "$0")/.."
bin="$(realpath "${1:-${CARGO_TARGET_DIR:-target}/debug/contrairl-gpu}")"
[ -x "$bin" ] || { echo "slurm-test: $bin not found; build it first (cargo build)" >&2; exit 1; }

SUDO=""
[ "$(id -u)" -ne 0 ] && SUDO="sudo"
need=()
command -v slurmctld >/dev/null 2>&1 || need+=(slurm-wlm)
command -v munged >/dev/null 2>&1 || need+=(munge)
if [ ${#need[@]} -gt 0 ]; then
  echo "slurm-test: installing ${need[*]}"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${need[@]}" >/dev/null
fi

t="$(mktemp -d /tmp/contrairl-slurm.XXXXXX)"
chmod 755 "$t"
mkdir -p "$t/state" "$t/spool" "$t/log" "$t/munge"
host="$(hostname -s)"
cpus="$(nproc)"
mem_mb=$(( $(awk '/MemTotal/ {print $2}' /proc/meminfo) / 1024 * 9 / 10 ))
# a key of our own: the test does not depend on (or change) the machine's munge setup
dd if=/dev/urandom of="$t/munge/munge.key" bs=1 count=1024 status=none
chmod 600 "$t/munge/munge.key"
cat > "$t/slurm.conf" <<EOF
ClusterName=contrairl-test
SlurmctldHost=$host
SlurmctldPort=16817
SlurmdPort=16818
SlurmUser=root
AuthType=auth/munge
AuthInfo=socket=$t/munge/munge.socket
StateSaveLocation=$t/state
SlurmdSpoolDir=$t/spool
SlurmctldPidFile=$t/slurmctld.pid
SlurmdPidFile=$t/slurmd.pid
SlurmctldLogFile=$t/log/slurmctld.log
SlurmdLogFile=$t/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
ReturnToService=2
MpiDefault=none
NodeName=$host CPUs=$cpus RealMemory=$mem_mb State=UNKNOWN
PartitionName=test Nodes=ALL Default=YES MaxTime=INFINITE State=UP
EOF
export SLURM_CONF="$t/slurm.conf"

stop() {
  rc=$?
  if [ $rc -ne 0 ]; then
    echo "slurm-test: FAILED (exit $rc); the daemons' logs:" >&2
    for f in "$t"/log/*; do echo "--- $f" >&2; tail -n 40 "$f" >&2 || true; done
    for f in "$t"/out/sweep/slurm/*.out "$t"/out/sweep/logs/*.log; do
      [ -f "$f" ] && { echo "--- $f" >&2; tail -n 20 "$f" >&2; }
    done
  fi
  for p in slurmd slurmctld; do
    [ -f "$t/$p.pid" ] && $SUDO kill "$(cat "$t/$p.pid")" 2>/dev/null || true
  done
  [ -f "$t/munge/munged.pid" ] && $SUDO kill "$(cat "$t/munge/munged.pid")" 2>/dev/null || true
  sleep 1
  $SUDO rm -rf "$t"
  exit $rc
}
trap stop EXIT

echo "slurm-test: starting munged, slurmctld and slurmd on $host ($cpus CPUs) in $t"
$SUDO munged --force --socket="$t/munge/munge.socket" --key-file="$t/munge/munge.key" \
  --pid-file="$t/munge/munged.pid" --log-file="$t/log/munged.log" --seed-file="$t/munge/munge.seed"
$SUDO slurmctld -f "$t/slurm.conf"
$SUDO slurmd -f "$t/slurm.conf"
for _ in $(seq 1 60); do
  sinfo -h -o %T 2>/dev/null | grep -q idle && break
  sleep 1
done
sinfo -h -o "%P %D %T" | grep -q idle || { echo "slurm-test: the node never became idle" >&2; sinfo >&2 || true; exit 1; }

cat > "$t/grid.toml" <<EOF
[base]
env = "swimmer"
demos = "$PWD/assets/demos/swimmer"
device = "cpu"
[set]
run.epochs = 2
run.eval_episodes = 1
run.score_epochs = 1
encoder.batch = 96
encoder.updates_per_epoch = 4
policy.updates_per_epoch = 20
policy.learning_starts = 40
policy.batch_size = 32
policy.hidden = [16, 16]
[axes]
seed = [0, 1]
EOF
out="$t/out"
"$bin" sweep --grid "$t/grid.toml" --out "$out" --slurm --threads 1 --slurm-args "--time=10"
for _ in $(seq 1 300); do
  [ -z "$(squeue -h 2>/dev/null)" ] && break
  sleep 1
done
[ -z "$(squeue -h)" ] || { echo "slurm-test: the array job did not finish in 300 s" >&2; squeue >&2; exit 1; }
status="$("$bin" sweep --status "$out")"
echo "$status"
echo "$status" | grep -q "2 runs — 2 done" || { echo "slurm-test: not both runs done" >&2; exit 1; }
for s in 0 1; do
  [ -f "$out/seed-$s/summary.md" ] || { echo "slurm-test: $out/seed-$s has no summary.md" >&2; exit 1; }
  grep -q "== slurm job" "$out/sweep/logs/seed-$s.log" || { echo "slurm-test: seed-$s was not run by Slurm" >&2; exit 1; }
done
[ "$(ls "$out/sweep/slurm" | wc -l)" -eq 2 ] || { echo "slurm-test: expected 2 task outputs" >&2; exit 1; }
# nothing left to submit
"$bin" sweep --grid "$t/grid.toml" --out "$out" --slurm | grep -q "nothing to submit"
echo "slurm-test: passed (2 array tasks ran; both run directories done)"
