"""Hardware in the loop: the twin plays the spindle for a controller outside its process.

Each 40 kHz main cycle the twin sends the 8 ADC codes of the tick to the controller and applies
the 4 duty codes it answers (:mod:`twin.hil.port`, the twin's side, called from the compiled tick
loop through the external-controller hook of :mod:`twin.sim.extctrl`). Two transports: ``shm://NAME``
(same host, one single-producer/single-consumer ring per direction in shared memory, spinning) and
``udp://HOST:PORT`` (a networked controller). Three modes: ``lockstep`` (no wall clock, every tick
waits for its answer: deterministic), ``soft`` (absolute deadlines ``T0 + k 25 us``, busy-wait,
misses counted) and ``strict`` (soft, stopped at the N-th miss). A watchdog holds the last duty
through missing answers and trips the amplifier after a run of them, as a real amplifier would.

The frames and states are written down in ``PROTOCOL.md`` beside this file; the port itself is C
(``native/hilport.c``, built once with the system's C compiler, :mod:`twin.hil.native`), so no
Python runs per tick on either side. :mod:`twin.hil.controller` is the reference controller (the
bit-exact firmware or the Verilated RTL behind the same protocol, with fault injection), and the
example a board developer copies from.
"""
