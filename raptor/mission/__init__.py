"""The zig-zag mission: state machine, line-following controllers, progress journal."""
