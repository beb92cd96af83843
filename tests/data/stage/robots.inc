# Macros for inherit.world: a chain fastbot -> bot -> position, with a nested ranger and sensor.
define short_laser ranger
(
  sensor( range [ 0.1 12.0 ]  fov 90.0  samples 5 )   # trailing comment
  color "black"
  size [ 0.05 0.05 0.1 ]
)

define bot position
(
  size [ 0.4 0.3 0.2 ]
  origin [ -0.05 0 0 0 ]
  drive "omni"
  color "red"
  short_laser( pose [ 0.1 0 0.05 0 ] )
)

define fastbot bot
(
  drive "car"
  color "blue"
  size [ 0.5 0.3 0.25 ]
  wheelbase 0.3
)
