"""The emulator: the vehicle side of every protocol, plus the world it flies in.

* ``world``: seeded forests of vertical poles (profiles ``paper``, ``default``, ``arena``),
  geometry queries, JSON save/load; ``world_for_seed`` maps an episode seed to its world.
* ``sensors``: exact ray-circle casting, the planar 360° lidar and the Crazyflie Multi-ranger
  (and flow-deck ``zrange``), producing ``flightstack.core.RangeScan`` values.
* dynamics, autopilot emulation and the MAVLink / CRTP / CAN servers live in sibling modules.

``sim_hil`` imports only ``flightstack.core`` from the flight stack and never the bridges
(``firmware_bridge``): both sides of each protocol are written independently.
"""
