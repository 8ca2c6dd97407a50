version: 1
label: gasket_tri
units: mm
conics:
- ellipse: {cx: -1.0167695557233641e-13, cy: 8.000000000000037, a: 32.18127611222392,
    b: 32.18127611222373, theta_deg: -45.98814469903757}
- ellipse: {cx: 0.0, cy: 8.0, a: 12.0, b: 12.0, theta_deg: 0.0}
- ellipse: {cx: 0.0, cy: -20.0, a: 4.999999999999999, b: 4.999999999999999, theta_deg: 0.0}
