version: 1
label: pair_13
units: mm
conics:
- ellipse: {cx: -26.5, cy: 0.0, a: 25.0, b: 13.000000000000002, theta_deg: 0.0}
- ellipse: {cx: 26.5, cy: 1.2333591032968307e-15, a: 24.0, b: 14.000000000000002,
    theta_deg: -75.0}
