# Many rocks of every size on undulating ground, a high and steeply pitched camera.
name: rocks_field_high_camera
seed: 12
artefacts: true
camera: {width: 204, height: 204, fov_deg: 40, mount_height: 1.4, pitch_deg: 25}
ground: {undulation: 0.07, roughness: 0.015}
rocks:
  - {center: [1.9, -0.4], radius: 0.1}
  - {center: [2.4, 0.7], radius: 0.2}
  - {center: [3.1, -1.1], radius: 0.3}
  - {center: [3.5, 0.2], radius: 0.15}
  - {center: [4.2, 1.3], radius: 0.25}
  - {center: [4.9, -0.6], radius: 0.12}
  - {center: [5.6, 0.9], radius: 0.35}
