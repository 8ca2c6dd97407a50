version: 1
label: pair_05
units: mm
conics:
- ellipse: {cx: -23.0, cy: -3.1974874803989127e-20, a: 23.0, b: 21.999999999999996,
    theta_deg: -15.000000000000034}
- ellipse: {cx: 23.0, cy: 2.123159941376775e-16, a: 19.0, b: 8.0, theta_deg: -14.999999999999982}
