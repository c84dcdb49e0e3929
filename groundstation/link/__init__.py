"""Links to a vehicle: transports, the MAVLink codec, the message bus, health, reconnect."""
