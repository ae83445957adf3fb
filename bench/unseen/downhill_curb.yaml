# A low curb and a shallow ditch on a gentle 4 degree slope, noisier range, a tall mount.
name: downhill_curb
seed: 22
artefacts: true
camera: {width: 204, height: 204, fov_deg: 40, mount_height: 1.2, pitch_deg: 22,
         noise_floor: 0.009, noise_rel: 0.003}
ground: {undulation: 0.05, roughness: 0.012, slope_deg: 4}
ditch: {from: 3.0, to: 3.4, depth: 0.3}
step: {at: 4.6, height: 0.12}
rocks:
  - {center: [2.2, 1.0], radius: 0.2}
