//! The world: parry2d obstacles and robot bodies, laser scans, collisions.
