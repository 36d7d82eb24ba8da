//! ROS costmap_2d's cost scale: what the bytes of a cost map mean, for the grid
//! ([`super::costmap`]) and its file formats ([`super::map_image`]) alike.

/// costmap_2d: free space.
pub const FREE: u8 = 0;
/// costmap_2d: the highest non-obstacle cost.
pub const MAX_NON_OBSTACLE: u8 = 252;
/// costmap_2d: the robot's inscribed radius touches an obstacle (treated as lethal).
pub const INSCRIBED: u8 = 253;
/// costmap_2d: an obstacle.
pub const LETHAL: u8 = 254;
/// costmap_2d: no information.
pub const UNKNOWN: u8 = 255;
