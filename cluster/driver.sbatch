#!/usr/bin/env bash
#SBATCH --job-name=tapsuite-paper
#SBATCH --time=7-00:00:00
#SBATCH --cpus-per-task=2
#SBATCH --mem=8G
#SBATCH --output=tapsuite-paper-%j.log
# The driver of scenes/paper.toml on a SLURM cluster (docs/running.md, "On a cluster").
#
#   cd /path/to/tapsuite && sbatch cluster/driver.sbatch        # add -A ACCOUNT -p PARTITION as usual
#
# This job holds the Dask scheduler (cluster/slurm_cluster.py, in the background) and the
# driver (`tapsuite run ... --scheduler-file ... --resume`), which writes the results file;
# the work units run in TAPSUITE_JOBS worker jobs that the launcher submits and keeps
# submitting as they end. The driver needs little: 2 cores, a few GB. When this job ends
# (done, its time limit, scancel) the launcher cancels the worker jobs. A job stopped before
# the run is complete loses at most the units in flight: submit it again, --resume continues.
#
# The same job runs the settling study that the N = 1000 scenes owe (docs/settling.md: 64
# beds at every amplitude, ~49 CPU-hours) with TAPSUITE_STUDY=settle:
#
#   sbatch --export=ALL,TAPSUITE_STUDY=settle,TAPSUITE_OUTPUT=studies/settling/paper cluster/driver.sbatch
#
# which runs `tapsuite settle SCENE -o OUTPUT $TAPSUITE_SETTLE_ARGS --scheduler-file ...` (the
# study continues the records in its folder; default arguments "--beds 64 --warmup 1", the
# paper study's design).
#
# Settings, from the environment (sbatch --export=ALL,TAPSUITE_JOBS=100 ...):
#   TAPSUITE_STUDY (run: the ensemble; settle: the settling study), TAPSUITE_SETTLE_ARGS,
#   TAPSUITE_JOBS (10), TAPSUITE_CORES (32), TAPSUITE_MEMORY (64GB), TAPSUITE_WALLTIME (24:00:00),
#   TAPSUITE_ACCOUNT, TAPSUITE_QUEUE (the worker jobs' -A and -p; default: SLURM's),
#   TAPSUITE_SCENE (scenes/paper.toml), TAPSUITE_OUTPUT (paper.h5),
#   TAPSUITE_PYTHON (.venv/bin/python of the submit folder), TAPSUITE_LAUNCHER_ARGS (more
#   arguments for cluster/slurm_cluster.py, e.g. "--lifetime 23h --job-extra=--constraint=cpu";
#   "--local 2" runs the whole script on one machine without SLURM, as the tests do).
set -euo pipefail
cd "${SLURM_SUBMIT_DIR:-$PWD}"
here=${TAPSUITE_HOME:-$PWD}
py=${TAPSUITE_PYTHON:-$here/.venv/bin/python}
scene=${TAPSUITE_SCENE:-scenes/paper.toml}
study=${TAPSUITE_STUDY:-run}
case "$study" in
  run) output=${TAPSUITE_OUTPUT:-paper.h5} ;;
  settle) output=${TAPSUITE_OUTPUT:-studies/settling/paper}
          read -r -a settle_args <<< "${TAPSUITE_SETTLE_ARGS:---beds 64 --warmup 1}" ;;
  *) echo "driver.sbatch: TAPSUITE_STUDY=$study: must be run or settle" >&2; exit 2 ;;
esac
sched=${TAPSUITE_SCHEDULER_FILE:-scheduler-${SLURM_JOB_ID:-$$}.json}

launcher=(--scheduler-file "$sched" --jobs "${TAPSUITE_JOBS:-10}" --cores "${TAPSUITE_CORES:-32}"
          --memory "${TAPSUITE_MEMORY:-64GB}" --walltime "${TAPSUITE_WALLTIME:-24:00:00}")
[ -n "${TAPSUITE_ACCOUNT:-}" ] && launcher+=(--account "$TAPSUITE_ACCOUNT")
[ -n "${TAPSUITE_QUEUE:-}" ] && launcher+=(--queue "$TAPSUITE_QUEUE")
read -r -a more <<< "${TAPSUITE_LAUNCHER_ARGS:-}"

rm -f "$sched"   # a file left by a killed job names a dead scheduler
"$py" "$here/cluster/slurm_cluster.py" "${launcher[@]}" ${more[@]+"${more[@]}"} &
cluster_pid=$!
trap 'kill -TERM "$cluster_pid" 2>/dev/null || true; wait "$cluster_pid" 2>/dev/null || true' EXIT

# The launcher writes the file once its workers are up, which takes as long as the queue does.
while [ ! -f "$sched" ]; do
  if ! kill -0 "$cluster_pid" 2>/dev/null; then
    echo "driver.sbatch: cluster/slurm_cluster.py ended before writing $sched (see above)" >&2
    exit 1
  fi
  sleep 1
done
# Exit status: tapsuite's (0 done, 1 failed units, 130 stopped: submit again to continue).
if [ "$study" = settle ]; then
  "$py" -m tapsuite settle "$scene" -o "$output" "${settle_args[@]}" --scheduler-file "$sched"
else
  "$py" -m tapsuite run edmd "$scene" -o "$output" --scheduler-file "$sched" --resume
fi
