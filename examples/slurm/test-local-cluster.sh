#!/bin/bash
# Runs the job-array example on a real one-node Slurm cluster started here on localhost, and checks
# the merged bank against a single-process run of the same job, file for file and byte for byte.
#
#   examples/slurm/test-local-cluster.sh path/to/massreach
#
# Needs root (slurmd runs jobs as their user), Debian's slurm-wlm and munge. Starts munged (as the
# munge user), slurmctld and slurmd with their state, spool, sockets and logs under a fresh temp
# dir, on non-default ports, without cgroups (proctrack/linuxproc, task/none); stops exactly the
# daemons it started, by their PIDs, whatever happens. Exit 77 (ctest: skipped) when it cannot run.
set -euo pipefail
massreach=$(realpath "$1")
here=$(cd "$(dirname "$0")" && pwd)
shards=${SHARDS:-3}

skip() {
  echo "SKIP: $*"
  exit 77
}
[[ $(id -u) == 0 ]] || skip "needs root"
for tool in munged mungekey slurmctld slurmd sbatch scontrol; do
  command -v "$tool" >/dev/null || skip "$tool not installed (Debian slurm-wlm, munge)"
done
id munge >/dev/null 2>&1 || skip "no munge user"

work=$(mktemp -d /tmp/massreach-slurm-XXXXXX)
chmod 755 "$work"
pids=()
cleanup() {
  local status=$?
  for pid in "${pids[@]}"; do kill "$pid" 2>/dev/null || true; done
  for pid in "${pids[@]}"; do
    for _ in $(seq 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
    kill -9 "$pid" 2>/dev/null || true
  done
  if [[ $status != 0 ]]; then
    for log in "$work"/*.log "$work"/jobs/*.log; do
      [[ -f $log ]] && { echo "--- $log"; tail -n 30 "$log"; }
    done
  fi
  rm -rf "$work"
  exit "$status"
}
trap cleanup EXIT

# A port pair nobody listens on, away from Slurm's 6817/6818.
base=$((17000 + RANDOM % 20000))

# munged as the munge user, with its own key, socket and state.
mkdir -p "$work/munge"
mungekey --create --keyfile "$work/munge/munge.key" --force >/dev/null
chown -R munge:munge "$work/munge"
chmod 700 "$work/munge"
chmod 600 "$work/munge/munge.key"
socket=$work/munge/munge.socket
runuser -u munge -- munged --socket "$socket" --key-file "$work/munge/munge.key" \
  --pid-file "$work/munge/munged.pid" --log-file "$work/munge/munged.log" \
  --seed-file "$work/munge/munged.seed" --force
for _ in $(seq 50); do [[ -s $work/munge/munged.pid ]] && break; sleep 0.1; done
pids+=("$(cat "$work/munge/munged.pid")")

host=$(hostname -s)
mkdir -p "$work/state" "$work/spool" "$work/jobs"
cat >"$work/slurm.conf" <<CONF
ClusterName=massreach-test
SlurmctldHost=$host(127.0.0.1)
SlurmctldPort=$base
SlurmdPort=$((base + 1))
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$socket
StateSaveLocation=$work/state
SlurmdSpoolDir=$work/spool
SlurmctldPidFile=$work/slurmctld.pid
SlurmdPidFile=$work/slurmd.pid
SlurmctldLogFile=$work/slurmctld.log
SlurmdLogFile=$work/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
MpiDefault=none
ReturnToService=2
MinJobAge=600
NodeName=$host NodeAddr=127.0.0.1 CPUs=$(nproc) State=UNKNOWN
PartitionName=local Nodes=$host Default=YES MaxTime=INFINITE State=UP
CONF
export SLURM_CONF=$work/slurm.conf

slurmctld -i -f "$SLURM_CONF"
for _ in $(seq 100); do [[ -s $work/slurmctld.pid ]] && break; sleep 0.1; done
pids+=("$(cat "$work/slurmctld.pid")")
slurmd -f "$SLURM_CONF"
for _ in $(seq 100); do [[ -s $work/slurmd.pid ]] && break; sleep 0.1; done
pids+=("$(cat "$work/slurmd.pid")")

# The node comes up idle once slurmd has registered.
for _ in $(seq 300); do
  state=$(scontrol show node "$host" 2>/dev/null | sed -n 's/.*State=\([A-Z+]*\).*/\1/p')
  [[ $state == IDLE* ]] && break
  sleep 0.1
done
[[ $state == IDLE* ]] || { echo "node $host not idle (state '$state')"; exit 1; }

# The job: a generated crowd target set, IK, a few BVH clips; 3 demos x 20 targets = 60 clips,
# in small chunks so each shard has several.
"$massreach" targets --samples 10 --actor-grid 2,1 --orientation random --seed 4 \
  --out "$work/targets.json" >/dev/null
job=(--targets "$work/targets.json" --ik --bvh 4 --backend cpu --chunk-points 1000)
"$massreach" retarget --quiet "${job[@]}" --out "$work/single" >/dev/null

cd "$work/jobs"
merge_job=$(MASSREACH=$massreach "$here/submit.sh" "$shards" "$work/bank" "${job[@]}")
echo "submitted $shards array tasks and merge job $merge_job"
for _ in $(seq 600); do
  state=$(scontrol show job "$merge_job" | sed -n 's/.*JobState=\([A-Z_]*\).*/\1/p')
  case $state in
    COMPLETED) break ;;
    FAILED | CANCELLED | TIMEOUT | NODE_FAIL | OUT_OF_MEMORY)
      echo "merge job $merge_job ended $state"
      exit 1
      ;;
  esac
  sleep 0.2
done
[[ $state == COMPLETED ]] || { echo "merge job $merge_job still $state"; exit 1; }

diff -r "$work/single" "$work/bank"
[[ ! -e $work/bank.shard0 ]] || { echo "the merge step left the shards behind"; exit 1; }
echo "ok: $shards Slurm array tasks merged == the single-process run, byte for byte ($(ls "$work/bank" | wc -l) files)"
