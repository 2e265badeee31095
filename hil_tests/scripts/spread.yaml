# The tank experiment's spread by hand: every boat to its own task at 2 s.
# (The daemon's allocator sends these in `flotilla run --sim`.)
commands:
  - {at_s: 2, send: go, boat: boat1, task: t1}
  - {at_s: 2, send: go, boat: boat2, task: t2}
  - {at_s: 2, send: go, boat: boat3, task: t3}
  - {at_s: 2, send: go, boat: boat4, task: t4}
