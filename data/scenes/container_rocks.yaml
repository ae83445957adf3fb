# The paper's setting: a PMD CamCube 1 m above rough ground, a container and five rocks.
name: container_rocks
seed: 0
artefacts: true          # mixed pixels, amplitude noise, dropouts, range wrap-around
camera: {width: 204, height: 204, fov_deg: 40, mount_height: 1.0, pitch_deg: 18,
         max_range: 7.5}
ground: {undulation: 0.05, roughness: 0.01}
boxes:
  - {center: [4.6, 1.2], size: [1.6, 1.5, 2.4], yaw_deg: 20}
rocks:
  - {center: [2.2, -0.6], radius: 0.18}
  - {center: [3.0, 0.9], radius: 0.12}
  - {center: [3.6, -1.4], radius: 0.25}
  - {center: [5.5, -0.3], radius: 0.2}
  - {center: [2.8, -1.8], radius: 0.15}
