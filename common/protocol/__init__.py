"""The wire: topic registry and tick schedule, clock, CDR codec, message helpers."""
