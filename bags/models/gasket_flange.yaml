version: 1
label: gasket_flange
units: mm
conics:
- ellipse: {cx: 8.4675034963361e-14, cy: 3.9524229663170776e-14, a: 53.490954546039504,
    b: 36.47161076885506, theta_deg: 7.63333123551244e-14}
- ellipse: {cx: -12.0, cy: 0.0, a: 15.999999999999998, b: 15.999999999999998, theta_deg: 0.0}
- ellipse: {cx: 31.0, cy: 0.0, a: 5.999999999999996, b: 5.999999999999996, theta_deg: 0.0}
