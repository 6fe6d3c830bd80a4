"""The emulator's protocol servers: the vehicle side of MAVLink, CRTP-over-UDP and DroneCAN.

Each server wraps one ``sim_hil.autopilot.Autopilot`` and speaks one real wire protocol on
loopback (or a CAN bus), so the flight stack's bridges and unmodified third-party clients
(pymavlink, MAVProxy, cflib) talk to the emulator exactly as to a vehicle.

Contract with the simulator (``sim_hil.simulator``, see ``/work/sim_interface.md``):

* construction: ``mavlink_server.MavlinkServer(autopilot, url, rng, faults)``,
  ``crtp_server.CrtpServer(autopilot, host, port, rng, faults)``,
  ``can_node.CanRangeNode(autopilot, channel_spec, rng, faults)``; ``faults`` is a
  ``sim_hil.faults.LinkFaults`` (``drop(rng) -> bool``, ``delay_s()``) or None;
  ``mocap_stream.MocapStream(url)`` is fed by ``Simulator.add_mocap_listener(stream.publish)``
  instead of an autopilot;
* ``endpoint``: the URL served, with the port really bound (``serve`` prints it);
* ``poll(now_s)`` is called from the simulator's single loop thread every tick (2 ms of
  vehicle time, and at least every 5 ms of wall time): drain the socket without blocking,
  handle requests by calling the autopilot's command methods, send the telemetry that is
  due on the vehicle clock ``now_s`` (``snapshot().time_s``);
* ``close()`` releases the socket or bus; every server counts malformed input in ``stats``;
* an exception while handling one inbound message (or building one outgoing one) is caught
  there, counted (``handler_error`` / ``telemetry_error``) and logged: ``poll`` never raises
  because of what a client sent.
"""
