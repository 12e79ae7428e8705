# vnav mission map 'hall' (20 x 14 cells of 1 m; map x = north, y = east).
# The take-off point is the origin of the local NED frame (as an autopilot's local
# position): the map is placed around it by its origin. One mapped obstacle, a block of
# shelving (north 4.5..8.5, east -4.5..3.5), stands between the take-off point and the goal
# (14.5, 2.0), so the path goes round its east end. deploy/scenarios/hall.toml renders it.
image: hall.pgm
resolution: 1.0
origin:
- -2.5
- -4.5
- 0.0
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196
mode: trinary
