#!/bin/bash
# One shard of a massreach bank per array task: task I of N computes the I-th of N slices of the
# clips (massreach retarget --shard I/N) into PREFIX.shardI; merge.sbatch joins them.
#
#   sbatch --array=0-$((N - 1)) bank.sbatch PREFIX [retarget options: --demos, --targets, --ik ...]
#
# MASSREACH names the binary (default: massreach on PATH).
#SBATCH --job-name=massreach-bank
#SBATCH --output=massreach-bank-%A_%a.log
#SBATCH --cpus-per-task=1
set -euo pipefail
prefix=$1
shift
exec "${MASSREACH:-massreach}" retarget --quiet \
  --shard "${SLURM_ARRAY_TASK_ID}/${SLURM_ARRAY_TASK_COUNT}" \
  --out "${prefix}.shard${SLURM_ARRAY_TASK_ID}" "$@"
