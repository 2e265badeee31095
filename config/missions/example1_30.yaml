# Paper Example 1 at its own scale in the HIL: 30 boats on the ring 1-2-3-4-1, from
# X0 = [5, 15, 5, 5] to E[Xd] = [13, 9, 6, 2], the printed gains and per-task betas of
# paper_example1.yaml, run by the daemon (flotilla run --sim) with real boat code.
# The paper's 4.5 m x 3.0 m tank cannot hold 15 boats around one task, so the site is a
# 9 m x 7 m simulated pool with the tasks on the corners of a 6 m x 4 m rectangle.
# At ~1.5 switches per boat per second and tens of seconds of travel the boats are
# re-tasked long before they arrive: with the commanded counting policy (the paper's)
# X is the model's chain all the same (tests/test_daemon_example1.py, docs/daemon_trials.md).
name: example1_30
site: hil_pool
duration_s: 120
circle_radius_m: 0.75            # 15 boats start around t2 on a sunflower out to 0.84 m; the
                                 # daemon counts a boat within circle_radius_m + 0.25 m of a task
tasks:                           # every circle >= 0.5 m from the walls: 1.5 - 0.75 = 0.75 m
  - {name: t1, position_m: [1.5, 1.5]}
  - {name: t2, position_m: [7.5, 1.5]}
  - {name: t3, position_m: [7.5, 5.5]}
  - {name: t4, position_m: [1.5, 5.5]}
graph:                           # ring 1-2-3-4-1 (Fig. 2a)
  - [t1, t2]
  - [t2, t3]
  - [t3, t4]
  - [t4, t1]
team:
  boats:
    - {name: boat1, system_id: 1, xbee_address: "0013A20040A10001", rigid_body_id: 1}
    - {name: boat2, system_id: 2, xbee_address: "0013A20040A10002", rigid_body_id: 2}
    - {name: boat3, system_id: 3, xbee_address: "0013A20040A10003", rigid_body_id: 3}
    - {name: boat4, system_id: 4, xbee_address: "0013A20040A10004", rigid_body_id: 4}
    - {name: boat5, system_id: 5, xbee_address: "0013A20040A10005", rigid_body_id: 5}
    - {name: boat6, system_id: 6, xbee_address: "0013A20040A10006", rigid_body_id: 6}
    - {name: boat7, system_id: 7, xbee_address: "0013A20040A10007", rigid_body_id: 7}
    - {name: boat8, system_id: 8, xbee_address: "0013A20040A10008", rigid_body_id: 8}
    - {name: boat9, system_id: 9, xbee_address: "0013A20040A10009", rigid_body_id: 9}
    - {name: boat10, system_id: 10, xbee_address: "0013A20040A1000A", rigid_body_id: 10}
    - {name: boat11, system_id: 11, xbee_address: "0013A20040A1000B", rigid_body_id: 11}
    - {name: boat12, system_id: 12, xbee_address: "0013A20040A1000C", rigid_body_id: 12}
    - {name: boat13, system_id: 13, xbee_address: "0013A20040A1000D", rigid_body_id: 13}
    - {name: boat14, system_id: 14, xbee_address: "0013A20040A1000E", rigid_body_id: 14}
    - {name: boat15, system_id: 15, xbee_address: "0013A20040A1000F", rigid_body_id: 15}
    - {name: boat16, system_id: 16, xbee_address: "0013A20040A10010", rigid_body_id: 16}
    - {name: boat17, system_id: 17, xbee_address: "0013A20040A10011", rigid_body_id: 17}
    - {name: boat18, system_id: 18, xbee_address: "0013A20040A10012", rigid_body_id: 18}
    - {name: boat19, system_id: 19, xbee_address: "0013A20040A10013", rigid_body_id: 19}
    - {name: boat20, system_id: 20, xbee_address: "0013A20040A10014", rigid_body_id: 20}
    - {name: boat21, system_id: 21, xbee_address: "0013A20040A10015", rigid_body_id: 21}
    - {name: boat22, system_id: 22, xbee_address: "0013A20040A10016", rigid_body_id: 22}
    - {name: boat23, system_id: 23, xbee_address: "0013A20040A10017", rigid_body_id: 23}
    - {name: boat24, system_id: 24, xbee_address: "0013A20040A10018", rigid_body_id: 24}
    - {name: boat25, system_id: 25, xbee_address: "0013A20040A10019", rigid_body_id: 25}
    - {name: boat26, system_id: 26, xbee_address: "0013A20040A1001A", rigid_body_id: 26}
    - {name: boat27, system_id: 27, xbee_address: "0013A20040A1001B", rigid_body_id: 27}
    - {name: boat28, system_id: 28, xbee_address: "0013A20040A1001C", rigid_body_id: 28}
    - {name: boat29, system_id: 29, xbee_address: "0013A20040A1001D", rigid_body_id: 29}
    - {name: boat30, system_id: 30, xbee_address: "0013A20040A1001E", rigid_body_id: 30}
initial: [5, 15, 5, 5]           # X0 (paper)
target: [13, 9, 6, 2]            # E[Xd] (paper)
target_tolerance: 1.0            # the printed gains' stationary mean is [13.59, 9.16, 5.47, 1.78]
gains:                           # as paper_example1.yaml: printed k_ij is written "tj->ti"
  explicit:
    "t2->t1": 2.1
    "t4->t1": 1.4
    "t1->t2": 1.5
    "t3->t2": 1.3
    "t2->t3": 0.9
    "t4->t3": 1.2
    "t1->t4": 0.1
    "t3->t4": 0.6
beta:                            # printed beta_1..beta_4; each edge the mean of its two ends
  per_task: {t1: 0.05, t2: 0.20, t3: 0.11, t4: 0.052}
radio:                           # RADIO
  baud: 115200
  pose_rate_hz: 5
simulation:
  site_size_m: [9.0, 7.0]
