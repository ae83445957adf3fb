# A long low wall across the far half and three boulders, a low camera pitched 14 degrees.
name: wall_and_boulders
seed: 23
artefacts: true
camera: {width: 204, height: 204, fov_deg: 40, mount_height: 0.8, pitch_deg: 14}
ground: {undulation: 0.06, roughness: 0.015}
boxes:
  - {center: [5.5, 0.0], size: [0.4, 4.0, 0.7], yaw_deg: 3}
rocks:
  - {center: [2.0, -0.7], radius: 0.25}
  - {center: [3.2, 0.9], radius: 0.35}
  - {center: [4.1, -1.4], radius: 0.15}
