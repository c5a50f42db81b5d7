"""Ensembles across processes and machines: multi-controller JAX (``jax.distributed``).

One process per host or GPU runs the same program; the member axis of a batch is sharded over the
devices of all processes (a global ``Mesh``), so a chunk is one SPMD computation and a batch-wide
decision (``neighbours.batch_any``: any member needs a list rebuild) is an all-reduce across the
processes (gloo on CPU, NCCL on GPU). Between chunks every process holds the whole batch on its host
(one ``process_allgather`` per chunk), so the one host loop (:mod:`ibmdem_jax.run.loop`) takes the
same decisions everywhere — frames, replays on overflow, stops — and process 0 writes the run file.
No scheduler or message passing of our own.

    ibmdem run SCENE --seeds 8 --coordinator HOST:PORT --num-processes 2 --process-id I --out RUN.h5
    ibmdem run SCENE --seeds 8 --distributed --out RUN.h5        # under SLURM: srun sets it all

A SIGTERM must reach every process (a scheduler's does): each one then stops after the same chunk.
"""

from __future__ import annotations

from typing import Any

import jax
import numpy as np


def initialize(coordinator: str | None = None, num_processes: int | None = None, process_id: int | None = None):
    """Join the process group: explicit coordinator / count / id, or (all None) what the cluster's
    environment gives (SLURM, Open MPI, …: ``jax.distributed.initialize``'s own detection). CPU
    collectives go through gloo."""
    jax.config.update("jax_cpu_collectives_implementation", "gloo")  # no effect on GPU collectives
    kw: dict[str, Any] = {}
    if coordinator is not None:
        kw = dict(coordinator_address=coordinator, num_processes=num_processes, process_id=process_id)
    jax.distributed.initialize(**kw)


def active() -> bool:
    """Whether this program runs as one of several processes."""
    return jax.process_count() > 1


def is_writer() -> bool:
    """Whether this process writes files (process 0)."""
    return jax.process_index() == 0


def members_sharding():
    """(split, replicated): the member axis over every device of every process, and a whole copy."""
    mesh = jax.sharding.Mesh(np.asarray(jax.devices()), ("members",))
    return (
        jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("members")),
        jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec()),
    )


def to_global(tree, batch: int):
    """Host pytree (the same values on every process) → global arrays: leaves with a leading axis of
    ``batch`` members sharded over all processes' devices, the others replicated."""
    split, whole = members_sharding()

    def one(a):
        a = np.asarray(a)
        sh = split if a.ndim and a.shape[0] == batch else whole
        return jax.make_array_from_callback(a.shape, sh, lambda idx: a[idx])

    return jax.tree_util.tree_map(one, tree)


def to_host(tree):
    """Global arrays → the whole values as numpy on every process (one all-gather)."""
    from jax.experimental import multihost_utils

    return multihost_utils.process_allgather(tree, tiled=True)


def call(fn, batch: int, *args):
    """``fn(*args)`` as one SPMD computation over the member axis; host values in and out."""
    return to_host(fn(*to_global(args, batch)))
