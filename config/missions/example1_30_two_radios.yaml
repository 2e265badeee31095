# Paper Example 1's 30 boats on two coordinator radios (docs/daemon.md, "Several radios").
# One 57,600-baud XBee carries about 16 boats at a 20 Hz pose relay (flotilla link-budget);
# 30 boats need two: radio 0 on channel 12 carries boats 1-15, radio 1 on channel 15 boats
# 16-30. Contiguous system ids: a pose relay message carries 8 consecutive ids, so 15
# interleaved boats (1, 3, 5, ...) would take 4 messages a cycle instead of 2 and no
# longer fit (flotilla check says so). The gains and betas are
# Example 1's scaled by 0.05 (the same stationary law, twenty times slower): the paper's
# 1.5 switches per boat per second would be 45 commands a second per radio, more than the
# link carries beside the poses. The same fleet on one radio is refused by the loader
# (tests/test_daemon_radios.py).
name: example1_30_two_radios
site: hil_pool
duration_s: 120
circle_radius_m: 0.75
tasks:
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
  boats:                         # radio: the index of the radio in radios that carries it
    - {name: boat1, system_id: 1, xbee_address: "0013A20040A10001", rigid_body_id: 1, radio: 0}
    - {name: boat2, system_id: 2, xbee_address: "0013A20040A10002", rigid_body_id: 2, radio: 0}
    - {name: boat3, system_id: 3, xbee_address: "0013A20040A10003", rigid_body_id: 3, radio: 0}
    - {name: boat4, system_id: 4, xbee_address: "0013A20040A10004", rigid_body_id: 4, radio: 0}
    - {name: boat5, system_id: 5, xbee_address: "0013A20040A10005", rigid_body_id: 5, radio: 0}
    - {name: boat6, system_id: 6, xbee_address: "0013A20040A10006", rigid_body_id: 6, radio: 0}
    - {name: boat7, system_id: 7, xbee_address: "0013A20040A10007", rigid_body_id: 7, radio: 0}
    - {name: boat8, system_id: 8, xbee_address: "0013A20040A10008", rigid_body_id: 8, radio: 0}
    - {name: boat9, system_id: 9, xbee_address: "0013A20040A10009", rigid_body_id: 9, radio: 0}
    - {name: boat10, system_id: 10, xbee_address: "0013A20040A1000A", rigid_body_id: 10, radio: 0}
    - {name: boat11, system_id: 11, xbee_address: "0013A20040A1000B", rigid_body_id: 11, radio: 0}
    - {name: boat12, system_id: 12, xbee_address: "0013A20040A1000C", rigid_body_id: 12, radio: 0}
    - {name: boat13, system_id: 13, xbee_address: "0013A20040A1000D", rigid_body_id: 13, radio: 0}
    - {name: boat14, system_id: 14, xbee_address: "0013A20040A1000E", rigid_body_id: 14, radio: 0}
    - {name: boat15, system_id: 15, xbee_address: "0013A20040A1000F", rigid_body_id: 15, radio: 0}
    - {name: boat16, system_id: 16, xbee_address: "0013A20040A10010", rigid_body_id: 16, radio: 1}
    - {name: boat17, system_id: 17, xbee_address: "0013A20040A10011", rigid_body_id: 17, radio: 1}
    - {name: boat18, system_id: 18, xbee_address: "0013A20040A10012", rigid_body_id: 18, radio: 1}
    - {name: boat19, system_id: 19, xbee_address: "0013A20040A10013", rigid_body_id: 19, radio: 1}
    - {name: boat20, system_id: 20, xbee_address: "0013A20040A10014", rigid_body_id: 20, radio: 1}
    - {name: boat21, system_id: 21, xbee_address: "0013A20040A10015", rigid_body_id: 21, radio: 1}
    - {name: boat22, system_id: 22, xbee_address: "0013A20040A10016", rigid_body_id: 22, radio: 1}
    - {name: boat23, system_id: 23, xbee_address: "0013A20040A10017", rigid_body_id: 23, radio: 1}
    - {name: boat24, system_id: 24, xbee_address: "0013A20040A10018", rigid_body_id: 24, radio: 1}
    - {name: boat25, system_id: 25, xbee_address: "0013A20040A10019", rigid_body_id: 25, radio: 1}
    - {name: boat26, system_id: 26, xbee_address: "0013A20040A1001A", rigid_body_id: 26, radio: 1}
    - {name: boat27, system_id: 27, xbee_address: "0013A20040A1001B", rigid_body_id: 27, radio: 1}
    - {name: boat28, system_id: 28, xbee_address: "0013A20040A1001C", rigid_body_id: 28, radio: 1}
    - {name: boat29, system_id: 29, xbee_address: "0013A20040A1001D", rigid_body_id: 29, radio: 1}
    - {name: boat30, system_id: 30, xbee_address: "0013A20040A1001E", rigid_body_id: 30, radio: 1}
initial: [5, 15, 5, 5]           # X0 (paper)
target: [13, 9, 6, 2]            # E[Xd] (paper)
target_tolerance: 1.0
gains:                           # Example 1's printed k_ij x 0.05 ("tj->ti" as in paper_example1.yaml)
  explicit:
    "t2->t1": 0.105
    "t4->t1": 0.07
    "t1->t2": 0.075
    "t3->t2": 0.065
    "t2->t3": 0.045
    "t4->t3": 0.06
    "t1->t4": 0.005
    "t3->t4": 0.03
beta:                            # Example 1's per-task betas x 0.05
  per_task: {t1: 0.0025, t2: 0.010, t3: 0.0055, t4: 0.0026}
radio:                           # shared by both radios
  baud: 57600
  pose_rate_hz: 20
radios:                          # one coordinator XBee each, on its own channel and port
  - {port: /dev/ttyUSB0, channel: 12, address: "0013A20040000001"}
  - {port: /dev/ttyUSB1, channel: 15, address: "0013A20040000002"}
simulation:
  site_size_m: [9.0, 7.0]
