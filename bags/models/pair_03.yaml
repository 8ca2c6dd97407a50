version: 1
label: pair_03
units: mm
conics:
- ellipse: {cx: -27.0, cy: -7.081996142065345e-16, a: 24.000000000000004, b: 17.0,
    theta_deg: 45.0}
- ellipse: {cx: 27.0, cy: 0.0, a: 24.0, b: 23.0, theta_deg: 0.0}
