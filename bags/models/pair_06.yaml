version: 1
label: pair_06
units: mm
conics:
- ellipse: {cx: -20.999999999999996, cy: 3.307436443160409e-16, a: 18.999999999999996,
    b: 13.999999999999998, theta_deg: -75.0}
- ellipse: {cx: 21.0, cy: 4.486867159214796e-31, a: 14.0, b: 8.0, theta_deg: 90.0}
