# Random U-engine designs of benchmarks/pss_random_designs.py (--space u), in the design-space schema of
# flpee_opt.design (the `design:` block of the design studies).  Every design draws each variable
# independently and uniformly in [lower, upper] and sets all of its `paths`; the engine file's own rules
# are checked on every design (DesignSpace.check).  All other values are those of `engine`.
engine: ../models/u_engine.yaml

design:
  # the engine file's friction laws as they are: the truth of this benchmark is time-stepping, which runs an
  # oscillatory wall law at a declared frequency only (the design studies' default, 'geometric', ties it to
  # each design's own cycle in the periodic solve; docs/friction.md)
  friction: engine
  variables:
    # Tube diameter: both branches and the return bend (one pipe bent into a U).  The rig has 40 mm; 30-50
    # mm changes the liquid mass and the swept volume by about -45 % / +55 % at a fixed stroke, while the
    # fixed 12-15 mm valves and 0.05 L dead volumes stay the same, so the gas springs change with it.
    diameter:
      paths: [columns.main.branches.cold.diameter, columns.main.branches.hot.diameter,
              columns.main.segments.bend.diameter]
      lower: 30 mm
      upper: 50 mm
    # Water level at rest, the same in both branches (a level difference would only offset the initial
    # displacement).  With the 450 mm cylinders it sets the gas volume above the liquid (200-300 mm of
    # clearance at rest: large to small compression ratio) and, with the bend, the liquid length.
    rest_level:
      paths: [columns.main.branches.cold.rest_level, columns.main.branches.hot.rest_level]
      lower: 200 mm
      upper: 300 mm
    # Length of the return bend: 300-450 mm around the rig's 383 mm; with the levels above the liquid
    # length spans 0.70-1.05 m, an open-U frequency of about 0.84-0.69 Hz.
    bend_length:
      paths: [columns.main.segments.bend.length]
      lower: 300 mm
      upper: 450 mm
    # Cut-off of the admission (heater -> expansion space): the hot level, as rise from its rest level,
    # at which the admission closes on the way down.  0 mm: admission over the whole upper half-stroke;
    # 40 mm: early cut-off (the initial displacement puts the hot level at +40 mm).  The rig has 20 mm.
    admission_close_level:
      paths: [valves.admission.close.level]
      lower: 0 mm
      upper: 40 mm
    # Closing of the exhaust on the way up (hot level as rise from rest): -20 mm closes it early (more
    # recompression of the residual gas), +20 mm late.  The rig has 0 mm.
    exhaust_close_level:
      paths: [valves.exhaust.close.level]
      lower: -20 mm
      upper: 20 mm
    # Delay of the exhaust opening after the bottom of the hot branch (actuator lag): 0-10 ms, against a
    # period of about 180 ms.  The rig has 0 ms.
    exhaust_open_delay:
      paths: [valves.exhaust.open.delay]
      lower: 0 ms
      upper: 10 ms
