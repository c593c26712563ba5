# Control box of the reduced-order model (paper eq. 10): v in m/s, w in rad/s.
v: [0.0, 2.0]
w: [-2.0, 2.0]
