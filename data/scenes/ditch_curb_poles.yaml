# Negative and thin obstacles: a ditch across the path, a curb, two poles and a crate.
name: ditch_curb_poles
seed: 0
artefacts: true
camera: {width: 204, height: 204, fov_deg: 40, mount_height: 1.0, pitch_deg: 18}
ground: {undulation: 0.03, roughness: 0.008}
ditch: {from: 2.8, to: 3.3, depth: 0.4}
step: {at: 5.0, height: 0.15}
poles:
  - {center: [3.9, 0.9], radius: 0.05, height: 1.5}
  - {center: [4.4, -1.2], radius: 0.04, height: 1.2}
boxes:
  - {center: [6.0, 0.4], size: [0.6, 0.6, 0.5], yaw_deg: 30}
