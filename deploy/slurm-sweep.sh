#!/bin/bash
# A ucavlink Monte Carlo campaign as a Slurm job array: each array task runs one shard (the
# shard comes from SLURM_ARRAY_TASK_ID / SLURM_ARRAY_TASK_COUNT), all write under one shared
# directory, and a dependent job merges them into the result one big run would give.
#
#   bash deploy/slurm-sweep.sh submit          # submits the array and the merge job
#   sbatch deploy/slurm-sweep.sh               # only the array (merge by hand afterwards)
#
# Settings (environment, all optional):
#   CAMPAIGN_DIR   shared output directory          (default: $PWD/campaign)
#   SWEEP_ARGS     the campaign's arguments          (default: both airframes, paper link,
#                                                     causal predictors, seeds 1..500)
#   UCAVLINK       the binary                        (default: ucavlink on PATH)
#
#SBATCH --job-name=ucavlink-sweep
#SBATCH --array=0-15
#SBATCH --cpus-per-task=4
#SBATCH --mem-per-cpu=256M
#SBATCH --time=00:30:00
#SBATCH --output=ucavlink-sweep-%A_%a.log
set -euo pipefail

CAMPAIGN_DIR=${CAMPAIGN_DIR:-$PWD/campaign}
SWEEP_ARGS=${SWEEP_ARGS:---airframe ucav-a,ucav-b --link paper --predictor causal --seeds 1..500}
UCAVLINK=${UCAVLINK:-ucavlink}
export CAMPAIGN_DIR SWEEP_ARGS UCAVLINK

if [[ "${1:-}" == "submit" ]]; then
    mkdir -p "$CAMPAIGN_DIR"
    array_job=$(sbatch --parsable "$0")
    # afterok: the merge runs only when every shard succeeded; it still checks that all
    # shards are there, belong to one campaign and are complete.
    sbatch --parsable --dependency="afterok:${array_job}" --job-name=ucavlink-sweep-merge \
        --cpus-per-task=1 --time=00:10:00 --output="ucavlink-sweep-merge-%j.log" \
        --wrap "$UCAVLINK sweep merge '$CAMPAIGN_DIR' --out '$CAMPAIGN_DIR/merged'"
    echo "submitted array job $array_job and its merge; results in $CAMPAIGN_DIR/merged"
    exit 0
fi

if [[ -z "${SLURM_ARRAY_TASK_ID:-}" ]]; then
    echo "run me with sbatch (an array task), or: bash $0 submit" >&2
    exit 2
fi

# Word splitting of SWEEP_ARGS is intended: it holds several arguments.
# shellcheck disable=SC2086
exec "$UCAVLINK" sweep $SWEEP_ARGS --out "$CAMPAIGN_DIR" --threads "${SLURM_CPUS_PER_TASK:-1}"
