"""USV fleet emulator: shared contract (keys, messages, scenarios, vessel model) and user tools."""
