version: 1
label: circles_90_a
units: mm
conics:
- ellipse: {cx: 0.0, cy: 0.0, a: 24.0, b: 24.0, theta_deg: 0.0}
- ellipse: {cx: 0.0, cy: 0.0, a: 16.0, b: 16.0, theta_deg: 0.0}
