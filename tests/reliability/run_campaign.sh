#!/bin/sh
# The long fault campaign (docs/reliability.md): the kill cases of faults_test.py repeated with
# ROUNDS different seeds and KILLS random kills of the ingest per round (CI runs one round of
# 20 kills). Prints each round's seed and result; exits non-zero at the first failure.
#
#   tests/reliability/run_campaign.sh build/tools/rold [ROUNDS=10] [KILLS=50] [WORK=/tmp/rold-campaign]
set -eu
ROLD=${1:?usage: run_campaign.sh ROLD [ROUNDS] [KILLS] [WORK]}
ROUNDS=${2:-10}
KILLS=${3:-50}
WORK=${4:-/tmp/rold-campaign}
HERE=$(cd "$(dirname "$0")" && pwd)
python3 "$HERE/faults_test.py" --rold "$ROLD" --work "$WORK" --make-fixture
round=1
while [ "$round" -le "$ROUNDS" ]; do
  seed=$((1000 + round))
  for case in ingest_kill9_at_20_random_points_resumes_identically ingest_kill9_inside_the_commit_resumes_identically \
              train_kill9_inside_checkpoint_writing_gives_identical_losses train_kill9_at_random_moments_gives_identical_losses; do
    ROLD_TEST_SEED=$seed ROLD_FAULT_KILLS=$KILLS python3 "$HERE/faults_test.py" --rold "$ROLD" --work "$WORK" "$case"
  done
  round=$((round + 1))
done
echo "run_campaign.sh: $ROUNDS rounds passed"
