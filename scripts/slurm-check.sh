#!/usr/bin/env bash
# A real Slurm check: installs Debian's slurmctld, slurmd and munge if they are
# missing, starts a one-node cluster on this machine, submits the sbatch array
# script that `batchrl plan --slurm` prints for a smoke-scale spec, waits for
# it, checks that the results dir is complete, and stops the daemons it started.
set -euo pipefail

cd "$(dirname "$0")/.."
BATCHRL="$PWD/target/release/batchrl"
SPEC="$PWD/experiments/quickstart.toml"
WORK=$(mktemp -d /tmp/batchrl-slurm.XXXXXX)
HOST=$(hostname)
PIDS=()

cleanup() {
  for pid in "${PIDS[@]}"; do kill "$pid" 2>/dev/null || true; done
  sleep 1
  for pid in "${PIDS[@]}"; do kill -9 "$pid" 2>/dev/null || true; done
}
trap cleanup EXIT

if ! command -v slurmctld >/dev/null || ! command -v slurmd >/dev/null || ! command -v munged >/dev/null || ! command -v sbatch >/dev/null; then
  echo "slurm-check: installing slurmctld, slurmd, munge and the Slurm client (Debian packages)"
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq slurmctld slurmd slurm-client munge >/dev/null
fi

mkdir -p "$WORK"/{state,spool,log,munge} /run/munge
if [ ! -s /etc/munge/munge.key ]; then
  dd if=/dev/urandom of=/etc/munge/munge.key bs=1024 count=1 status=none
fi
chmod 400 /etc/munge/munge.key
munged --force --socket="$WORK/munge/munge.socket" --pid-file="$WORK/munge/munged.pid" \
  --log-file="$WORK/munge/munged.log" --seed-file="$WORK/munge/munged.seed"
PIDS+=("$(cat "$WORK/munge/munged.pid")")

cat > "$WORK/slurm.conf" <<CONF
ClusterName=batchrl
SlurmctldHost=$HOST
AuthType=auth/munge
AuthInfo=socket=$WORK/munge/munge.socket
SlurmUser=root
SlurmdUser=root
StateSaveLocation=$WORK/state
SlurmdSpoolDir=$WORK/spool
SlurmctldPidFile=$WORK/slurmctld.pid
SlurmdPidFile=$WORK/slurmd.pid
SlurmctldLogFile=$WORK/log/slurmctld.log
SlurmdLogFile=$WORK/log/slurmd.log
SlurmctldPort=46817
SlurmdPort=46818
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
MpiDefault=none
ReturnToService=2
SchedulerType=sched/backfill
NodeName=$HOST CPUs=$(nproc) State=UNKNOWN
PartitionName=debug Nodes=$HOST Default=YES MaxTime=INFINITE State=UP OverSubscribe=YES
CONF
export SLURM_CONF="$WORK/slurm.conf"

slurmctld -f "$SLURM_CONF"
for _ in $(seq 50); do [ -s "$WORK/slurmctld.pid" ] && break; sleep 0.2; done
PIDS+=("$(cat "$WORK/slurmctld.pid")")
slurmd -f "$SLURM_CONF"
for _ in $(seq 50); do [ -s "$WORK/slurmd.pid" ] && break; sleep 0.2; done
PIDS+=("$(cat "$WORK/slurmd.pid")")

for _ in $(seq 60); do
  state=$(sinfo -h -o %T 2>/dev/null || true)
  case "$state" in idle*|mixed*|alloc*) break ;; esac
  sleep 1
done
echo "slurm-check: one-node cluster up ($HOST: $(sinfo -h -o '%T %c CPUs'))"

OUT="$WORK/results/quickstart/smoke"
"$BATCHRL" plan "$SPEC" --scale smoke --out "$OUT" --cache "$WORK/batches" --slurm --shards 3 > "$WORK/job.sh"
echo "slurm-check: submitting $(grep -c '^#SBATCH' "$WORK/job.sh") #SBATCH lines, 3 array tasks"
if ! sbatch --wait "$WORK/job.sh" > "$WORK/sbatch.out" 2>&1; then
  cat "$WORK/sbatch.out" "$OUT"/slurm/*.log 2>/dev/null || true
  echo "slurm-check: the array job failed" >&2
  exit 1
fi
cat "$WORK/sbatch.out"

"$BATCHRL" plan "$SPEC" --scale smoke --out "$OUT" --cache "$WORK/batches" > "$WORK/plan.txt"
if grep -qE ' (pending|running|failed) ' "$WORK/plan.txt"; then
  cat "$WORK/plan.txt"
  echo "slurm-check: the results dir is incomplete" >&2
  exit 1
fi
for f in "$OUT/summary.md" "$OUT/figures/quickstart.png"; do
  [ -s "$f" ] || { echo "slurm-check: $f is missing" >&2; exit 1; }
done
runs=$(find "$OUT/runs" -name '*.mcap' | wc -l)
echo "slurm-check: ok: every cell done by 3 Slurm array tasks, $runs run logs, summary and figures written"
