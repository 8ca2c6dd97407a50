version: 1
label: ring_01
units: mm
conics:
- ellipse: {cx: 0.0, cy: 0.0, a: 29.999999999999996, b: 29.999999999999996, theta_deg: 0.0}
- ellipse: {cx: 0.0, cy: 0.0, a: 12.0, b: 12.0, theta_deg: 0.0}
