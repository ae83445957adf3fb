# A higher curb and a wider ditch farther away, a crate beyond them.
name: curb_ditch_far
seed: 14
artefacts: true
camera: {width: 204, height: 204, fov_deg: 40, mount_height: 1.1, pitch_deg: 16}
ground: {undulation: 0.03, roughness: 0.01}
ditch: {from: 3.6, to: 4.3, depth: 0.5}
step: {at: 2.2, height: 0.22}
boxes:
  - {center: [5.8, 0.8], size: [0.9, 0.7, 0.8], yaw_deg: 10}
