"""What runs on the Pi in HIL: PX4's simulator MAVLink API (protocol), its sockets (transport) and the link that
is the vehicle's sensor source and motor sink over them."""
