#!/bin/bash
# Submits a massreach bank to Slurm as N array tasks and a merge that runs when all succeeded.
# Prints the merge job's id.
#
#   examples/slurm/submit.sh N PREFIX [retarget options...]
#
# Run it where the result directory is visible to every node (a shared file system); sbatch
# options such as --partition go in SBATCH_* environment variables (SBATCH_PARTITION=...).
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
count=$1
prefix=$2
shift 2
array=$(sbatch --parsable --array="0-$((count - 1))" "$here/bank.sbatch" "$prefix" "$@")
sbatch --parsable --dependency="afterok:${array%%;*}" --kill-on-invalid-dep=yes \
  "$here/merge.sbatch" "$prefix" "$count"
