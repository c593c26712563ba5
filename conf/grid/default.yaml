# State grid over (px, py, theta) in hj_reachability's convention: theta (axis 2) is periodic
# and excludes hi. The laptop default; experiment=paper uses (100, 100, 60).
lo: [-5.0, -5.0, -3.141592653589793]
hi: [5.0, 5.0, 3.141592653589793]
shape: [50, 50, 30]
periodic_dims: [2]
