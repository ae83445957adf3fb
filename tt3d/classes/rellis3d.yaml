# RELLIS-3D's label ids (utils rellis.yaml; the lower 16 bits of a .label file) for a ground
# robot: what tt3d eval --classes rellis3d counts as traversable, obstacle or leaves out.
# Labels stand as the annotators gave them: grass is traversable, whatever its height.
name: RELLIS-3D
classes:
  0: [void, ignore]
  1: [dirt, traversable]
  3: [grass, traversable]
  4: [tree, obstacle]
  5: [pole, obstacle]
  6: [water, ignore]
  7: [sky, ignore]
  8: [vehicle, obstacle]
  9: [object, obstacle]
  10: [asphalt, traversable]
  12: [building, obstacle]
  15: [log, obstacle]
  17: [person, obstacle]
  18: [fence, obstacle]
  19: [bush, obstacle]
  23: [concrete, traversable]
  27: [barrier, obstacle]
  31: [puddle, traversable]
  33: [mud, traversable]
  34: [rubble, obstacle]
