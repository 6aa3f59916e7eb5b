#!/usr/bin/env bash
# The merge: every shard's records into one folder, and its tables and report.
#SBATCH --job-name=tpgp-merge
#SBATCH --cpus-per-task=1
#SBATCH --mem=2G
set -euo pipefail
shards=()
for k in $(seq 1 "$TPGP_SHARDS"); do shards+=("$TPGP_OUT/shard-$k"); done
exec "$TPGP" merge --out "$TPGP_OUT/all" "${shards[@]}"
