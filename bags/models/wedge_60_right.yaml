version: 1
label: wedge_60_right
units: mm
conics:
- ellipse: {cx: -21.499999999999996, cy: 0.0, a: 18.0, b: 15.999999999999998, theta_deg: 0.0}
- ellipse: {cx: 21.500000000000004, cy: 0.0, a: 21.0, b: 17.0, theta_deg: 0.0}
