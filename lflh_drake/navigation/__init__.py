"""Navigation without a map: an occupancy grid built from scans, A*, and DWA."""
