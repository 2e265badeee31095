"""The daemon as components on a bus: each one a step() over its inputs and outputs.

=============  ==========================================  ==========================================
component      in                                          out
=============  ==========================================  ==========================================
``mocap``      a MocapSource (NatNet, the HIL's)           ``flotilla/<site>/mocap`` MocapFrame
``radio``      serial port; ``mocap``; ``cmd/<boat>``      serial port (relay, heartbeat, commands);
               Command and Order; ``operator``             ``telemetry/<boat>`` Telemetry;
               OperatorOrder; ``switching/*`` (onboard)    ``outcome/<boat>``; ``switch/<boat>``
``allocation`` ``mocap``; ``telemetry/*``; the radio's     ``cmd/<boat>`` Command / Order;
               heartbeat (ready); ``outcome/*``;           ``state`` AllocationState; ``operator``;
               ``switch/*``; ``ctl`` queries               ``switching/*`` (onboard)
``recorder``   ``flotilla/<site>/**``                      an MCAP file
=============  ==========================================  ==========================================

Every component also publishes ``heartbeat/<node>`` (Heartbeat, every
``HEARTBEAT_S``) and holds a liveliness token ``alive/<node>``; see
:mod:`.liveness` for who reacts to whose loss, and how.

The same component code runs on two buses with one interface
(:mod:`.lockstep_bus`, :mod:`.zenoh_bus`): the lockstep bus, in one process
on the HIL's simulated clock (what a component publishes in one step is
delivered, in publish order, at the next step: deterministic, no threads),
and the Zenoh bus between processes on the wall clock (:mod:`.process`,
``flotilla component``).
"""
