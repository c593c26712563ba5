# @package filter
# The safety filter's QP (ocr_vn.runtime.SafetyFilter), shared by the benchmark, its replays and one episode.
objective: paper        # the choice among safe twists: paper (eq. 16) | weighted | turn
speed_limit:            # an intervention's forward speed: at most share x the nominal's, never under floor
  enabled: false        # off: the QP may use the whole box (docs/decisions/speed-limit.md measures both)
  share: 1.0
  floor: 0.2            # m/s
