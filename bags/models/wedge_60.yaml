version: 1
kind: object
label: wedge_60
units: mm
faces:
- name: wedge_60_left
  label: wedge_60_left
  position: [-47.63139720814413, 0.0, -27.499999999999996]
  rotation:
    matrix:
    - [0.8660254037844388, 0.0, -0.49999999999999994]
    - [0.0, 1.0, 0.0]
    - [0.49999999999999994, 0.0, 0.8660254037844387]
- name: wedge_60_right
  label: wedge_60_right
  position: [47.63139720814413, 0.0, -27.499999999999996]
  rotation:
    matrix:
    - [0.8660254037844388, 0.0, 0.49999999999999994]
    - [0.0, 1.0, 0.0]
    - [-0.49999999999999994, 0.0, 0.8660254037844387]
tolerances: {angle_deg: 2.0, d_c: 0.02, theta_n1_deg: 2.0, theta_n2_deg: 2.0, theta_u_deg: 2.0,
  radius_ratio: 0.03, separation: 0.02, separation_ratio: 0.03}
