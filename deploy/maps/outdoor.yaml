# vnav example map 'outdoor' (60x40 cells of 1 m; map x = north, y = east).
# Written by `vnav plan --write-examples`; benchmark start [2.5, 2.5], goal [57.5, 37.5].
image: outdoor.pgm
resolution: 1.0
origin:
- 0.0
- 0.0
- 0.0
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196
mode: trinary
