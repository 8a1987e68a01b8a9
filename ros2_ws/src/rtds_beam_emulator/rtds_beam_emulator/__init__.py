"""rtds_beam_emulator: The physical substructure: emulated beam (single mode or FE), or a lab's driver."""
