# The paper's tank experiment with the beta term designed by Flotilla
# (beta: auto, docs/beta_design.md) instead of the paper's hand-set 0.005:
# k = 0.01 balances every edge at the target [1, 1, 1, 1], so the design is
# beta = 0.01 on every edge and the target is absorbing. Everything else as
# tank_experiment.yaml.
name: tank_experiment_auto
site: mcoste_tank
duration_s: 240                  # "4-minute runs"
circle_radius_m: 0.25            # boats circle a task at 0.25 m radius (paper)

# The tank is 4.5 m (x, long side) by 3.0 m (y); origin at one corner, z up.
# The four tasks sit on the corners of a 2.5 m x 1.5 m rectangle centred in
# the tank, so every circle stays at least 0.5 m from the walls
# (x: 1.0 - 0.25 = 0.75 m and 4.5 - 3.5 - 0.25 = 0.75 m; y: 0.75 - 0.25 = 0.5 m).
tasks:
  - {name: t1, position_m: [1.0, 0.75]}
  - {name: t2, position_m: [3.5, 0.75]}
  - {name: t3, position_m: [3.5, 2.25]}
  - {name: t4, position_m: [1.0, 2.25]}

graph:                           # the paper's ring 1-2-3-4-1
  - [t1, t2]
  - [t2, t3]
  - [t3, t4]
  - [t4, t1]

team:                            # N = 4 boats; ids and addresses are examples,
  boats:                         # set them to the real hardware before a run
    - {name: boat1, system_id: 1, xbee_address: "0013A20040A1B2C1", rigid_body_id: 1}
    - {name: boat2, system_id: 2, xbee_address: "0013A20040A1B2C2", rigid_body_id: 2}
    - {name: boat3, system_id: 3, xbee_address: "0013A20040A1B2C3", rigid_body_id: 3}
    - {name: boat4, system_id: 4, xbee_address: "0013A20040A1B2C4", rigid_body_id: 4}

initial: [4, 0, 0, 0]            # X0 = [4, 0, 0, 0] (paper)
target: [1, 1, 1, 1]             # Xd = [1, 1, 1, 1] (paper)

gains:                           # "k_ij = 0.01 on every edge" (paper), both directions;
  explicit:                      # "src->dst" is the flow from src to dst (1/s)
    "t1->t2": 0.01
    "t2->t1": 0.01
    "t2->t3": 0.01
    "t3->t2": 0.01
    "t3->t4": 0.01
    "t4->t3": 0.01
    "t4->t1": 0.01
    "t1->t4": 0.01

beta: auto                       # designed for this N and target (flotilla design)

mocap:                           # OptiTrack / Motive, the defaults written out
  server: 127.0.0.1
  transport: multicast
  multicast_group: 239.255.42.99
  command_port: 1510
  data_port: 1511
  rate_hz: 120                   # the paper's OptiTrack rate
  up_axis: y                     # Motive default is Y-up; the tank frame is z-up
  pose_timeout_s: 1.0

radio:                           # XBee link, the defaults written out
  port: /dev/ttyUSB0
  baud: 57600
  api_mode: 2
  module: xbee-802.15.4
  pose_rate_hz: 20
  heartbeat_hz: 1
  signing: true
