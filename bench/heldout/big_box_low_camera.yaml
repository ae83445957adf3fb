# A large crate close to the camera (it fills a third of the view), a low, less pitched mount.
name: big_box_low_camera
seed: 11
artefacts: true
camera: {width: 204, height: 204, fov_deg: 40, mount_height: 0.7, pitch_deg: 12,
         noise_floor: 0.008, noise_rel: 0.003}
ground: {undulation: 0.04, roughness: 0.012}
boxes:
  - {center: [2.6, -0.3], size: [1.2, 2.0, 1.5], yaw_deg: -15}
rocks:
  - {center: [1.8, 1.0], radius: 0.14}
  - {center: [4.5, 1.6], radius: 0.22}
