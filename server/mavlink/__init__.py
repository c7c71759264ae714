"""The server's MAVLink side: UDP endpoints, routing by system id, vehicle state, commands."""
