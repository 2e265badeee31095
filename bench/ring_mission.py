"""A ring mission of M tasks and N boats as YAML text, for the design scale benchmark.

Tasks sit on a circle (2 m apart); the target is uneven (``1 + 0.5 sin``
around the ring, as fractions of N) so that the designed gains differ from
edge to edge; all boats start on the first quarter of the ring. Gains are
designed (``min_outflow`` 1.5 1/s, as the paper's Example 1). With
``beta_fraction`` > 0 every task gets the beta ``beta_fraction * 0.75 / (N/M)``
(1/(s*robot)): a fraction of the reversal onset at the mean, so that the
closed second moments stay valid and the per-edge beta terms are exercised.

    .venv/bin/python bench/ring_mission.py 200 10000 > /tmp/ring200.yaml
"""

import math
import sys


def ring_mission_yaml(n_tasks, n_boats, beta_fraction=0.2, duration_s=60):
    names = [f"t{k + 1}" for k in range(n_tasks)]
    radius = 2.0 / (2 * math.sin(math.pi / n_tasks)) if n_tasks > 1 else 0.0
    lines = [f"# {n_tasks}-task ring, {n_boats} boats (bench/ring_mission.py)",
             f"name: ring{n_tasks}_n{n_boats}", "site: simulation", f"duration_s: {duration_s}",
             "circle_radius_m: 0.25", "tasks:"]
    for k, name in enumerate(names):
        a = 2 * math.pi * k / n_tasks
        lines.append(f"  - {{name: {name}, position_m: [{radius * math.cos(a):.4f}, {radius * math.sin(a):.4f}]}}")
    lines.append("graph:")
    for k in range(n_tasks):
        lines.append(f"  - [{names[k]}, {names[(k + 1) % n_tasks]}]")
    lines.append(f"team: {{N: {n_boats}}}")
    weights = [1 + 0.5 * math.sin(2 * math.pi * k / n_tasks) for k in range(n_tasks)]
    total = sum(weights)
    quarter = max(1, n_tasks // 4)
    lines.append("initial: {fractions: [" + ", ".join(
        f"{1 / quarter:.12g}" if k < quarter else "0" for k in range(n_tasks)) + "]}")
    lines.append("target: {fractions: [" + ", ".join(f"{w / total:.12g}" for w in weights) + "]}")
    lines += ["gains:", "  design: {min_outflow: 1.5}"]
    if beta_fraction > 0:
        b = beta_fraction * 0.75 / (n_boats / n_tasks)
        lines += ["beta:", "  per_task: {" + ", ".join(f"{n}: {b:.6g}" for n in names) + "}"]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    m, n = int(sys.argv[1]), int(sys.argv[2])
    frac = float(sys.argv[3]) if len(sys.argv) > 3 else 0.2
    sys.stdout.write(ring_mission_yaml(m, n, frac))
