"""Synthetic missions built in code (benchmarks and tests at scales no shipped file has)."""

import dataclasses
import math

import numpy as np

from .types import Task


def ring_mission(template, n_tasks, n_boats, k=0.01, spacing_m=2.0):
    """``template`` re-shaped into a ring of ``n_tasks`` tasks ``spacing_m`` apart, gain
    ``k`` (1/s) both ways on every edge, no beta, ``n_boats`` spread evenly (as the
    initial allocation and the target), the team given as a number."""
    radius = spacing_m / (2 * math.sin(math.pi / n_tasks))
    ang = 2 * math.pi * np.arange(n_tasks) / n_tasks
    tasks = tuple(Task(f"t{i + 1}", (float(radius * math.cos(a)), float(radius * math.sin(a))))
                  for i, a in enumerate(ang))
    edges = tuple(sorted(tuple(sorted((i, (i + 1) % n_tasks))) for i in range(n_tasks)))
    K = np.zeros((n_tasks, n_tasks))
    for i, j in edges:
        K[i, j] = K[j, i] = k
    K -= np.diag(K.sum(axis=0))
    init = np.bincount(np.arange(n_boats) % n_tasks, minlength=n_tasks)
    return dataclasses.replace(template, name=f"ring{n_tasks}", tasks=tasks, edges=edges, K=K,
                               beta=np.zeros_like(K), n_robots=n_boats, boats=(), initial=init,
                               target=init)
