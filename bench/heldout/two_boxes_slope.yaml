# Two boxes on a 6 degree slope, turned, with a pole; noisier range.
name: two_boxes_slope
seed: 13
artefacts: true
camera: {width: 204, height: 204, fov_deg: 40, mount_height: 1.0, pitch_deg: 18,
         noise_floor: 0.01, noise_rel: 0.004}
ground: {undulation: 0.05, roughness: 0.01, slope_deg: 6}
boxes:
  - {center: [3.4, 1.3], size: [0.8, 0.8, 0.9], yaw_deg: 40}
  - {center: [5.2, -1.0], size: [2.0, 1.0, 2.2], yaw_deg: 5}
poles:
  - {center: [2.6, -0.8], radius: 0.06, height: 1.8}
