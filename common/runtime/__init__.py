"""What runs a process: the bus, its inbox and outbox, flags, signals, the tick loop."""
