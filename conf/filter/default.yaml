# @package filter
# The simulated filters' settings (sim.filter_settings.FilterSettings), shared by the benchmark, its
# replays and one episode. Every default is what the tables in docs/ were made with.
objective: paper        # the choice among safe twists: paper (eq. 16) | weighted | turn
weights: [10.0, 1.0]    # (k_v (m/s)^-2, k_w (rad/s)^-2) of weighted and turn: a v change costs 10 w changes (docs/decisions/qp-objective.md)
slack_weight: 1000.0    # lambda of eq. 16: the paper's value
tie_break:              # the turn objective's head-on rule (ocr_vn.runtime.TieBreak)
  opposed_angle: 0.5235987755982988   # rad (pi/6): how close to head-on the nominal must drive
  turn_rate: 0.7853981633974483       # rad/s (pi/4): the least turn it asks for
  side: gradient        # gradient (the sign of dV/dtheta) | scan (the freer front quarter) first
  gradient_tolerance: 0.01            # m/rad: |dV/dtheta| at or under it prefers no side
  scan_tolerance: 0.05                # m: quarters' mean ranges this close prefer no side
stall:                  # a record says blocked when the filter holds the robot still this long
  seconds: 1.0          # s: a judgement (50 steps at 50 Hz), no sweep chose it; only records and planners read it
  speed: 0.05           # m/s: the filtered v is under it...
  nominal_speed: 0.5    # m/s: ...while the nominal asks for more
lead: null              # s: every filter reads ahead by this for every policy; null: each robot profile's lead
                        # (ocr_vn/runtime/profiles.py: agile 0, smooth 0.2, go1 and go1_slow 0.5; docs/decisions/lead.md)
speed_limit:            # an intervention's forward speed: at most share x the nominal's, never under floor
  enabled: false        # off: the QP may use the whole box (docs/decisions/speed-limit.md measures both)
  share: 1.0
  floor: 0.2            # m/s
oracle:
  margin: 0.1           # m: the level the exact value is compared with, a cushion for the grid's interpolation
  lattice: 3            # points per axis of the bound lattice whose grids are solved once per scene (docs/decisions/oracle.md)
cbf:
  alpha: 1.0            # 1/s: the barrier's class-K gain
  margin: 0.1           # m added to the robot radius
  lead: true            # read the barrier at the pose the lead predicts, as OCR and the oracles read their value
obstacle_motion:        # the filters among moving obstacles (ocr_speed_bound, ocr_speed_scan) add the obstacles' speed to dbar_xy
  speed: 0.8            # m/s: ocr_speed_bound's assumption, the fastest obstacle it plans for (docs/decisions/moving-obstacles.md)
  window: 0.5           # s: ocr_speed_scan holds its largest scan's estimate this long (an occluded mover keeps its speed)
front_cone: 1.5707963267948966  # rad (pi/2): ocr_cone and ocr_cone_no_cal keep only the readings in this front cone (docs/decisions/indoor-settings.md)
abs:                    # the ABS baseline's switch (sim.abs_baseline.runtime.ReachAvoidFilter; docs/abs.md)
  threshold: 0.1        # m: the reach-avoid value under which it searches a recovery twist
  steps: 10             # the most gradient steps of one search
  step_size: 0.2        # each step's length in action units (the box mapped to [-1, 1] per axis)
