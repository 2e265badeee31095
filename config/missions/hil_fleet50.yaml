# 50 boats on a ring of 10 tasks in a 12 m x 8 m simulated pool: the HIL's scale benchmark
# (bench/hil_mission.py --fleet50). At 57,600 baud one radio carries 16 boats at 20 Hz, so the
# pose relay runs at 115,200 baud and 5 Hz here (flotilla link-budget says it fits).
name: hil_fleet50
site: hil_pool
duration_s: 120
circle_radius_m: 0.25
tasks:
  - {name: t1, position_m: [9.000, 4.000]}
  - {name: t2, position_m: [8.427, 5.763]}
  - {name: t3, position_m: [6.927, 6.853]}
  - {name: t4, position_m: [5.073, 6.853]}
  - {name: t5, position_m: [3.573, 5.763]}
  - {name: t6, position_m: [3.000, 4.000]}
  - {name: t7, position_m: [3.573, 2.237]}
  - {name: t8, position_m: [5.073, 1.147]}
  - {name: t9, position_m: [6.927, 1.147]}
  - {name: t10, position_m: [8.427, 2.237]}
graph:
  - [t1, t2]
  - [t2, t3]
  - [t3, t4]
  - [t4, t5]
  - [t5, t6]
  - [t6, t7]
  - [t7, t8]
  - [t8, t9]
  - [t9, t10]
  - [t10, t1]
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
    - {name: boat31, system_id: 31, xbee_address: "0013A20040A1001F", rigid_body_id: 31}
    - {name: boat32, system_id: 32, xbee_address: "0013A20040A10020", rigid_body_id: 32}
    - {name: boat33, system_id: 33, xbee_address: "0013A20040A10021", rigid_body_id: 33}
    - {name: boat34, system_id: 34, xbee_address: "0013A20040A10022", rigid_body_id: 34}
    - {name: boat35, system_id: 35, xbee_address: "0013A20040A10023", rigid_body_id: 35}
    - {name: boat36, system_id: 36, xbee_address: "0013A20040A10024", rigid_body_id: 36}
    - {name: boat37, system_id: 37, xbee_address: "0013A20040A10025", rigid_body_id: 37}
    - {name: boat38, system_id: 38, xbee_address: "0013A20040A10026", rigid_body_id: 38}
    - {name: boat39, system_id: 39, xbee_address: "0013A20040A10027", rigid_body_id: 39}
    - {name: boat40, system_id: 40, xbee_address: "0013A20040A10028", rigid_body_id: 40}
    - {name: boat41, system_id: 41, xbee_address: "0013A20040A10029", rigid_body_id: 41}
    - {name: boat42, system_id: 42, xbee_address: "0013A20040A1002A", rigid_body_id: 42}
    - {name: boat43, system_id: 43, xbee_address: "0013A20040A1002B", rigid_body_id: 43}
    - {name: boat44, system_id: 44, xbee_address: "0013A20040A1002C", rigid_body_id: 44}
    - {name: boat45, system_id: 45, xbee_address: "0013A20040A1002D", rigid_body_id: 45}
    - {name: boat46, system_id: 46, xbee_address: "0013A20040A1002E", rigid_body_id: 46}
    - {name: boat47, system_id: 47, xbee_address: "0013A20040A1002F", rigid_body_id: 47}
    - {name: boat48, system_id: 48, xbee_address: "0013A20040A10030", rigid_body_id: 48}
    - {name: boat49, system_id: 49, xbee_address: "0013A20040A10031", rigid_body_id: 49}
    - {name: boat50, system_id: 50, xbee_address: "0013A20040A10032", rigid_body_id: 50}
initial: [5, 5, 5, 5, 5, 5, 5, 5, 5, 5]
target: [5, 5, 5, 5, 5, 5, 5, 5, 5, 5]
gains:
  design: {min_outflow: 0.01}
beta: 0.0
radio:
  baud: 115200
  pose_rate_hz: 5
simulation:
  site_size_m: [12.0, 8.0]
