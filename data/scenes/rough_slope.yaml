# Traversable but difficult: a 10 degree slope with rough ground and scattered small rocks.
name: rough_slope
seed: 0
artefacts: true
camera: {width: 204, height: 204, fov_deg: 40, mount_height: 1.0, pitch_deg: 18}
ground: {undulation: 0.08, roughness: 0.02, slope_deg: 10}
rocks:
  - {center: [2.5, 0.5], radius: 0.3}
  - {center: [4.0, -1.0], radius: 0.1}
  - {center: [4.8, 1.1], radius: 0.08}
