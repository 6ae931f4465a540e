"""MAVLink microservices: each handles the messages of its protocol and ticks; none does I/O."""
