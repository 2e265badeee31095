# Paper Example 2 / Table 1, N = 52, right half (beta_i != 0): the same ring and
# betas as Example 1, allocations given as fractions of N.
name: paper_table1_n52
site: simulation
duration_s: 10                   # the paper samples t > 2 s but gives no end time
circle_radius_m: 0.25

# A simulation: positions only place the tasks inside the 4.5 m x 3.0 m tank.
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

team: {N: 52}

# X0 = [25%, 25%, 0%, 50%] and E[Xd] = [50%, 50%, 0%, 0%] (paper). Fractions
# become whole robots by largest-remainder rounding, ties to the lower task.
initial: {fractions: [0.25, 0.25, 0, 0.5]}
target: {fractions: [0.5, 0.5, 0, 0]}

# The paper does not print K for Table 1; it is designed as in Example 1:
# eq. 9 with diag(K) <= -1.5 I.
gains:
  design: {min_outflow: 1.5}

# "the same values for the parameters beta_i as in Example 1" (1/(s*robot));
# each edge uses the mean of its two endpoints' betas, in both directions.
beta:
  per_task: {t1: 0.05, t2: 0.20, t3: 0.11, t4: 0.052}
