#!/usr/bin/env bash
# A real Slurm check: installs Debian's slurmctld, slurmd and munge if they are
# missing, starts a one-node cluster on this machine, submits the sbatch array
# script that `batchrl plan --slurm` prints for a smoke-scale spec, waits for
# it, checks that the results dir is complete; then submits a longer sweep,
# stops its two array tasks mid-run (`scancel`, and `scancel --batch --signal
# TERM`, the signal `#SBATCH --signal=B:TERM@60` sends), checks that they
# checkpointed, resubmits it and checks that its MCAP payloads are those of an
# uninterrupted run; and stops the daemons it started.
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

# Stopping and resubmitting: two array tasks, each running one long run cell.
SPEC2="$WORK/stop.toml"
cat > "$SPEC2" <<'TOML'
name = "slurm-stop"
description = "BCQ on small random Pendulum batches, long enough to be stopped mid-run"
envs = ["Pendulum-v0"]
batches = ["random"]
seeds = [0, 1]
iterations = 3_000

[[agents]]
name = "BCQ"
config = { vae_hidden = 32, batch_size = 32, n_target = 2 }

[eval]
every = 250
value_every = 50
loss_every = 50
episodes = 2
mc_samples = 4
value_samples = 8

[batch.random]
transitions = 300
TOML
REF="$WORK/results/stop-reference"
OUT2="$WORK/results/stop"
echo "slurm-check: an uninterrupted reference run of $SPEC2"
"$BATCHRL" run "$SPEC2" --out "$REF" --cache "$WORK/batches" --jobs 2 > "$WORK/reference.out" 2>&1 \
  || { cat "$WORK/reference.out"; echo "slurm-check: the reference run failed" >&2; exit 1; }
"$BATCHRL" plan "$SPEC2" --out "$OUT2" --cache "$WORK/batches" --slurm --shards 2 > "$WORK/stop.sh"
for line in '#SBATCH --signal=B:TERM@60' '#SBATCH --requeue'; do
  grep -qxF -- "$line" "$WORK/stop.sh" || { echo "slurm-check: no '$line' in the script" >&2; exit 1; }
done
grep -q '^exec ' "$WORK/stop.sh" || { echo "slurm-check: the script does not exec batchrl" >&2; exit 1; }
JOB=$(sbatch --parsable "$WORK/stop.sh")
JOB=${JOB%%;*}
ckpt() { echo "$OUT2/checkpoints/Pendulum-v0/random/BCQ/seed$1.ckpt"; }
for _ in $(seq 600); do
  [ -f "$(ckpt 0)" ] && [ -f "$(ckpt 1)" ] && break
  sleep 0.2
done
if ! [ -f "$(ckpt 0)" ] || ! [ -f "$(ckpt 1)" ]; then
  cat "$OUT2"/slurm/*.log 2>/dev/null || true
  echo "slurm-check: the array tasks did not checkpoint within 120 s" >&2
  exit 1
fi
# Each run log exists and has progressed past its first checkpoint: stop them.
scancel "${JOB}_0"
scancel --batch --signal=TERM "${JOB}_1"
for _ in $(seq 300); do
  [ -z "$(squeue -h -j "$JOB" 2>/dev/null)" ] && break
  sleep 0.2
done
[ -z "$(squeue -h -j "$JOB" 2>/dev/null)" ] || { echo "slurm-check: the stopped tasks are still queued" >&2; exit 1; }
for task in 0 1; do
  log="$OUT2/slurm/${JOB}_${task}.log"
  if ! grep -q 'interrupted: .* run the same command again to resume' "$log" \
     || ! grep -q 'interrupted (checkpointed)' "$log"; then
    cat "$log" 2>/dev/null || true
    echo "slurm-check: array task $task did not stop by checkpointing" >&2
    exit 1
  fi
  [ ! -e "$OUT2/cells/run__Pendulum-v0__random__BCQ__seed$task.done" ] \
    || { echo "slurm-check: task $task finished before it was stopped" >&2; exit 1; }
done
echo "slurm-check: scancel and scancel --batch --signal=TERM stopped both tasks; each checkpointed"
if ! sbatch --wait "$WORK/stop.sh" > "$WORK/sbatch2.out" 2>&1; then
  cat "$WORK/sbatch2.out" "$OUT2"/slurm/*.log 2>/dev/null || true
  echo "slurm-check: the resubmitted array job failed" >&2
  exit 1
fi
# The sha256 of every run log's messages (path, topic, sequence, payload;
# not their log times) must be the uninterrupted run's.
payload_hash() {
  python3 - "$1" <<'PY'
import hashlib, pathlib, struct, sys

def records(buf):
    i = 0
    while i + 9 <= len(buf):
        op, n = buf[i], struct.unpack_from("<Q", buf, i + 1)[0]
        yield op, buf[i + 9:i + 9 + n]
        i += 9 + n

def string(b, i):
    n = struct.unpack_from("<I", b, i)[0]
    return b[i + 4:i + 4 + n].decode(), i + 4 + n

def messages(buf, topics):
    for op, body in records(buf):
        if op == 0x04:  # channel
            cid = struct.unpack_from("<H", body, 0)[0]
            topics[cid] = string(body, 4)[0]
        elif op == 0x05:  # message
            cid, seq = struct.unpack_from("<HI", body, 0)
            yield topics[cid], seq, body[22:]
        elif op == 0x06:  # chunk (written uncompressed)
            compression, i = string(body, 28)
            assert compression == "", compression
            n = struct.unpack_from("<Q", body, i)[0]
            yield from messages(body[i + 8:i + 8 + n], topics)

root = pathlib.Path(sys.argv[1]) / "runs"
h = hashlib.sha256()
logs = sorted(root.rglob("*.mcap"))
assert logs, root
for log in logs:
    data = log.read_bytes()
    assert data[:8] == b"\x89MCAP0\r\n", log
    h.update(str(log.relative_to(root)).encode())
    for topic, seq, payload in messages(data[8:], {}):
        h.update(b"%s %d " % (topic.encode(), seq) + payload)
print(len(logs), h.hexdigest())
PY
}
want=$(payload_hash "$REF")
got=$(payload_hash "$OUT2")
if [ "$want" != "$got" ]; then
  echo "slurm-check: resumed payloads $got differ from the uninterrupted run's $want" >&2
  exit 1
fi
cmp -s "$REF/summary.md" "$OUT2/summary.md" || { diff "$REF/summary.md" "$OUT2/summary.md" >&2; exit 1; }
echo "slurm-check: ok: resubmitted, both stopped runs resumed to the uninterrupted run's payloads ($want)"
