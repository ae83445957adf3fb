width: 8
height: 6
fx: 10.0
fy: 10.0
cx: 3.5
cy: 2.5
depth: z
depth_scale: 0.001
