# Paper Example 1 (Silva, Edwards, Hsieh, Sec. "Numerical Simulations"):
# 30 robots on the ring 1-2-3-4-1, from X0 = [5, 15, 5, 5] to Xd = [13, 9, 6, 2],
# with the printed gains and the printed per-task betas (Fig. 2c).
name: paper_example1
site: simulation
duration_s: 10                   # the paper samples t > 2 s but gives no end time; the mean
                                 # settles at about 1.6 1/s (slowest eigenvalue of K), so 10 s is ample
circle_radius_m: 0.25

# A simulation: the positions only place the tasks inside the paper's
# 4.5 m x 3.0 m tank (corners of a 2.5 m x 1.5 m rectangle, as in tank_experiment.yaml).
tasks:
  - {name: t1, position_m: [1.0, 0.75]}
  - {name: t2, position_m: [3.5, 0.75]}
  - {name: t3, position_m: [3.5, 2.25]}
  - {name: t4, position_m: [1.0, 2.25]}

graph:                           # ring 1-2-3-4-1 (Fig. 2a)
  - [t1, t2]
  - [t2, t3]
  - [t3, t4]
  - [t4, t1]

team: {N: 30}

initial: [5, 15, 5, 5]           # X0 (paper)
target: [13, 9, 6, 2]            # E[Xd] (paper)
# The printed gains are rounded to one decimal, so their stationary mean is
# about [13.59, 9.16, 5.47, 1.78], not exactly the target: within 1 robot.
target_tolerance: 1.0

# Printed k_ij = K[i, j] (1-based) is the flow from task j to task i (docs/model.md),
# so k_ij is written "tj->ti" here:
gains:
  explicit:
    "t2->t1": 2.1                # k12
    "t4->t1": 1.4                # k14
    "t1->t2": 1.5                # k21
    "t3->t2": 1.3                # k23
    "t2->t3": 0.9                # k32
    "t4->t3": 1.2                # k34
    "t1->t4": 0.1                # k41
    "t3->t4": 0.6                # k43

# Printed beta_1..beta_4 (1/(s*robot)). Each edge uses the mean of its two
# endpoints' betas, in both directions (docs/missions.md, docs/model.md).
beta:
  per_task: {t1: 0.05, t2: 0.20, t3: 0.11, t4: 0.052}
