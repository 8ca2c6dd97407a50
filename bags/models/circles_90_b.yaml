version: 1
label: circles_90_b
units: mm
conics:
- ellipse: {cx: 0.0, cy: 0.0, a: 22.0, b: 22.0, theta_deg: 0.0}
- ellipse: {cx: 0.0, cy: 0.0, a: 18.0, b: 18.0, theta_deg: 0.0}
