version: 1
kind: object
label: circles_90
units: mm
faces:
- name: circles_90_a
  label: circles_90_a
  position: [-24.748737341529164, 0.0, -24.74873734152916]
  rotation:
    matrix:
    - [0.7071067811865475, 0.0, -0.7071067811865475]
    - [0.0, 1.0, 0.0]
    - [0.7071067811865475, 0.0, 0.7071067811865476]
- name: circles_90_b
  label: circles_90_b
  position: [24.748737341529164, 0.0, -24.74873734152916]
  rotation:
    matrix:
    - [0.7071067811865475, 0.0, 0.7071067811865475]
    - [0.0, 1.0, 0.0]
    - [-0.7071067811865475, 0.0, 0.7071067811865476]
tolerances: {angle_deg: 2.0, d_c: 0.02, theta_n1_deg: 2.0, theta_n2_deg: 2.0, theta_u_deg: 2.0,
  radius_ratio: 0.03, separation: 0.02, separation_ratio: 0.03}
