version: 1
label: pair_11
units: mm
conics:
- ellipse: {cx: -26.0, cy: -9.42741585889552e-17, a: 24.0, b: 22.999999999999996,
    theta_deg: 15.000000000000009}
- ellipse: {cx: 26.000000000000004, cy: 0.0, a: 24.000000000000004, b: 17.0, theta_deg: 0.0}
