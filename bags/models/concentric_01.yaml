version: 1
label: concentric_01
units: mm
conics:
- ellipse: {cx: 0.0, cy: 0.0, a: 32.0, b: 32.0, theta_deg: 0.0}
- ellipse: {cx: 0.0, cy: 0.0, a: 10.0, b: 10.0, theta_deg: 0.0}
