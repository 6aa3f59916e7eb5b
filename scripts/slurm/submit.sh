#!/usr/bin/env bash
# Submits a sharded tpgp evaluation to SLURM: the preparation job, then an array of
# SHARDS `tpgp eval --shard k/SHARDS` tasks after it, then the merge after all of them.
#
#   scripts/slurm/submit.sh SHARDS OUT [tpgp eval arguments...]
#   scripts/slurm/submit.sh --resubmit K[,K...] SHARDS OUT [the same arguments...]
#
# --resubmit runs only the named shards again (a failed or pre-empted task resumes from
# its records) and a new merge after them; nothing is prepared again. Arguments are
# passed to every job as words (no spaces inside one). TPGP names the binary (default:
# target/release/tpgp beside this script's repository); extra sbatch options go in
# SBATCH_ARGS (e.g. "--partition=cpu --time=04:00:00"). Prints the job ids:
# prepare, array, merge.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
resubmit=""
if [[ "${1:-}" == "--resubmit" ]]; then
  resubmit="${2:?--resubmit needs shard numbers, e.g. 3 or 2,5}"
  shift 2
fi
shards="${1:?usage: submit.sh [--resubmit K,...] SHARDS OUT [tpgp eval arguments...]}"
out="${2:?usage: submit.sh [--resubmit K,...] SHARDS OUT [tpgp eval arguments...]}"
shift 2
[[ "$shards" =~ ^[1-9][0-9]*$ ]] || { echo "submit.sh: SHARDS must be a positive number, not '$shards'" >&2; exit 2; }
tpgp="${TPGP:-$(cd "$here/../.." && pwd)/target/release/tpgp}"
[[ -x "$tpgp" ]] || { echo "submit.sh: $tpgp is not an executable (build it: cargo xtask build, or set TPGP)" >&2; exit 2; }
mkdir -p "$out/logs"
out="$(cd "$out" && pwd)"
export TPGP="$tpgp" TPGP_OUT="$out" TPGP_SHARDS="$shards" TPGP_EVAL_ARGS="$*"
# shellcheck disable=SC2206 # SBATCH_ARGS is words by design
extra=(${SBATCH_ARGS:-})
common=(--parsable --export=ALL "${extra[@]}")
if [[ -z "$resubmit" ]]; then
  prep=$(sbatch "${common[@]}" --output="$out/logs/prepare-%j.log" "$here/prepare.sbatch")
  after=(--dependency="afterok:$prep")
  tasks="1-$shards"
else
  prep="-"
  after=()
  tasks="$resubmit"
fi
array=$(sbatch "${common[@]}" "${after[@]}" --array="$tasks" \
  --output="$out/logs/shard-%a-%A.log" "$here/shard.sbatch")
merge=$(sbatch "${common[@]}" --dependency="afterok:$array" \
  --output="$out/logs/merge-%j.log" "$here/merge.sbatch")
echo "$prep $array $merge"
