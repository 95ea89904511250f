"""What every stage shares: errors, registries, settings, atomic files, torch parts, timing."""
