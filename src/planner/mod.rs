//! Terrain-aware cost maps and the Smooth MPPI planner (CPU and WGSL).
