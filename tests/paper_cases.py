"""Shared hand-built cases for the model and simulator tests (paper Example 1, docs/model.md); no tests here."""

import numpy as np

from ground_station.model.gains import gain_matrix

# Ring 1-2-3-4-1 as 0-based edges.
RING = ((0, 1), (1, 2), (2, 3), (0, 3))
X0 = np.array([5, 15, 5, 5])
N = 30
# Printed gains k_ij = K[i, j] (1-based), flow from task j to task i: key (src, dst).
EXAMPLE1_K = gain_matrix(4, {(1, 0): 2.1, (3, 0): 1.4, (0, 1): 1.5, (2, 1): 1.3,
                             (1, 2): 0.9, (3, 2): 1.2, (0, 3): 0.1, (2, 3): 0.6})
PER_TASK_BETA = np.array([0.05, 0.20, 0.11, 0.052])


def per_edge_beta(per_task=PER_TASK_BETA, edges=RING, scale=1.0):
    """Symmetric beta matrix, each edge the mean of its endpoints (times ``scale``)."""
    b = np.zeros((4, 4))
    for i, j in edges:
        b[i, j] = b[j, i] = scale * 0.5 * (per_task[i] + per_task[j])
    return b


EXAMPLE1_BETA = per_edge_beta()
