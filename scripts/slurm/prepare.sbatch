#!/usr/bin/env bash
# The preparation job: makes what the shards need — the benchmark, HPoser, the learned
# baselines' networks — once, before the array starts (the shards run with --no-prepare
# and refuse instead of racing to build them). submit.sh sets the TPGP_* variables.
#SBATCH --job-name=tpgp-prepare
#SBATCH --cpus-per-task=2
#SBATCH --mem=8G
set -euo pipefail
echo "tpgp prepare on $(hostname): ${TPGP_PREPARE:-$TPGP eval --prepare-only $TPGP_EVAL_ARGS}"
if [[ -n "${TPGP_PREPARE:-}" ]]; then
  bash -c "$TPGP_PREPARE"
else
  # shellcheck disable=SC2086 # the arguments are words by design
  "$TPGP" eval --prepare-only $TPGP_EVAL_ARGS
fi
