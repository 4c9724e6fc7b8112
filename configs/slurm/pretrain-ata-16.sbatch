#!/bin/bash
# ATA pre-training on 16 nodes (docs/scale-out.md): one rold rank per node, its threads on the
# node's cores, the paper's global batch of 512 split 32 rows per rank. Submit from the
# directory that holds configs/ and shards/ on a filesystem every node mounts:
#
#   sbatch configs/slurm/pretrain-ata-16.sbatch
#
# Slurm sends SIGTERM 5 minutes before the time limit (--signal); the rank that gets it
# stops every rank at one checkpoint (the next step) and the job ends with exit 0. The
# dependency=singleton chain then runs the same script again, which resumes exactly from
# that checkpoint, until the run is complete (`rold train` says "the run is already
# complete" and the last job in the chain ends at once).
#SBATCH --job-name=rold-pretrain-ata
#SBATCH --nodes=16
#SBATCH --ntasks-per-node=1
#SBATCH --cpus-per-task=32
#SBATCH --exclusive
#SBATCH --time=24:00:00
#SBATCH --signal=TERM@300
#SBATCH --dependency=singleton
#SBATCH --output=runs/pretrain/ata-%j.log
set -euo pipefail

RUN=${RUN:-runs/pretrain/ata}
SHARDS=${SHARDS:-shards/oxe}
THREADS=${SLURM_CPUS_PER_TASK:-32}

# Queue the next link of the chain first: it waits (singleton) until this job has ended,
# and finds the run complete if this job finishes it.
if [[ ! -f "$RUN/status.json" ]] || ! grep -q '"state": "finished"' "$RUN/status.json"; then
  sbatch --quiet "$0"
fi

# One rank per node; Slurm's PMIx starts MPI (Open MPI built with PMIx, as Debian's is).
# --kill-on-bad-exit: a rank that fails or is killed ends the whole step (and the next link
# resumes from the last checkpoint).
srun --mpi=pmix --kill-on-bad-exit=1 --cpu-bind=none \
  rold train --config configs/train-ata.yaml \
    --set run="$RUN" --set data.shards="$SHARDS" --set threads="$THREADS"
