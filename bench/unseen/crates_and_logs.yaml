# Small crates and low rocks in a cluttered yard, a mid-height camera pitched 20 degrees.
name: crates_and_logs
seed: 21
artefacts: true
camera: {width: 204, height: 204, fov_deg: 40, mount_height: 0.9, pitch_deg: 20}
ground: {undulation: 0.04, roughness: 0.012}
boxes:
  - {center: [2.3, 0.6], size: [0.4, 0.5, 0.35], yaw_deg: 20}
  - {center: [3.8, -0.9], size: [0.6, 0.4, 0.5], yaw_deg: -35}
rocks:
  - {center: [2.9, -0.3], radius: 0.18}
  - {center: [4.6, 0.8], radius: 0.28}
poles:
  - {center: [5.3, -0.2], radius: 0.07, height: 1.2}
