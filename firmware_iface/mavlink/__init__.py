"""MAVLink 2 backend (pymavlink), the companion's end; imported only when a link string asks for it.

Modules: :mod:`.transport` (link strings → UDP / TCP / serial byte pipes, reconnects),
:mod:`.signing` (MAVLink 2 signing keys, a codec that checks signatures safely),
:mod:`.mapping` (typed messages ↔ MAVLink messages, units and frames, both directions),
:mod:`.link` (what both ends of a MAVLink link share: codecs, I/O thread, framing,
STATUSTEXT) and :mod:`.companion` (the companion role, what
``open_link("udp:…", "companion")`` returns).

The vehicle end is an autopilot (ArduPilot Rover); the sim emulates it in
:mod:`sim.autopilot`, on top of :mod:`.link` and :mod:`.mapping`.
"""
