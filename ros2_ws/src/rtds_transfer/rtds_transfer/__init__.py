"""rtds_transfer: The transfer system: delays the interface command (delay line of rtds_core)."""
