#!/bin/bash
# Joins the N shards bank.sbatch wrote (PREFIX.shard0 .. PREFIX.shard<N-1>) into PREFIX, byte for
# byte the result of the unsharded run, then removes the shards. Submit it dependent on the array:
#
#   sbatch --dependency=afterok:ARRAY_JOB_ID merge.sbatch PREFIX N
#SBATCH --job-name=massreach-merge
#SBATCH --output=massreach-merge-%j.log
set -euo pipefail
prefix=$1
count=$2
shards=()
for ((i = 0; i < count; ++i)); do shards+=("${prefix}.shard${i}"); done
"${MASSREACH:-massreach}" merge "$prefix" "${shards[@]}"
rm -rf "${shards[@]}"
