version: 1
label: gasket_hex
units: mm
conics:
- ellipse: {cx: 6.900679684181356e-15, cy: 6.404767480258409e-14, a: 43.6481044285717,
    b: 43.64810442857167, theta_deg: 23.5347058735087}
- ellipse: {cx: 4.0, cy: 3.0, a: 20.0, b: 20.0, theta_deg: 0.0}
