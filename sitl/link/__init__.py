"""MAVLink links: the PX4 simulator bridge and the test-harness link (lockstep, framing, transports)."""
