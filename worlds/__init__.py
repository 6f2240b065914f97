"""World files (data): each ``*.toml`` here is one world, loaded by core.world."""
