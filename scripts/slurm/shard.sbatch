#!/usr/bin/env bash
# One shard of the evaluation: array task k runs `tpgp eval --shard k/n` into its own
# folder. A resubmitted task resumes its folder's records (only what is missing runs).
# Resources: `tpgp bench` measures 0.9 GB peak for a 64-sample TPGP batch and 0.3 GB for
# one plan (docs/performance.md); the default benchmark's largest batch is 24 samples.
#SBATCH --job-name=tpgp-shard
#SBATCH --cpus-per-task=2
#SBATCH --mem=4G
set -euo pipefail
k="${SLURM_ARRAY_TASK_ID:?run this as an array job (submit.sh)}"
echo "tpgp shard $k/$TPGP_SHARDS on $(hostname)"
# shellcheck disable=SC2086 # the arguments are words by design
exec "$TPGP" eval --no-prepare --shard "$k/$TPGP_SHARDS" \
  --out "$TPGP_OUT/shard-$k" $TPGP_EVAL_ARGS
