# Bounds of the random U-engine designs of benchmarks/pss_random_designs.py.
#
# Every design draws each parameter below independently and uniformly in [low, high] (in `unit`) and
# applies it to all the dotted `paths` with the same overrides as `flpee simulate --set PATH=VALUE`
# (flpee_opt.config.load_model), so the engine file's validation runs on every design.  All other
# values are those of `engine`.
engine: models/u_engine.yaml

parameters:
  # Tube diameter: both branches and the return bend (one pipe bent into a U).  The rig has 40 mm; 30-50
  # mm changes the liquid mass and the swept volume by about -45 % / +55 % at a fixed stroke, while the
  # fixed 12-15 mm valves and 0.05 L dead volumes stay the same, so the gas springs change with it.
  - name: diameter
    paths:
      - columns.main.branches.cold.diameter
      - columns.main.branches.hot.diameter
      - columns.main.segments.bend.diameter
    low: 30
    high: 50
    unit: mm

  # Water level at rest, the same in both branches (a level difference would only offset the initial
  # displacement).  With the 450 mm cylinders it sets the gas volume above the liquid (200-300 mm of
  # clearance at rest: large to small compression ratio) and, with the bend, the liquid length.
  - name: rest_level
    paths:
      - columns.main.branches.cold.rest_level
      - columns.main.branches.hot.rest_level
    low: 200
    high: 300
    unit: mm

  # Length of the return bend: 300-450 mm around the rig's 383 mm; with the levels above the liquid
  # length spans 0.70-1.05 m, an open-U frequency of about 0.84-0.69 Hz.
  - name: bend_length
    paths: [columns.main.segments.bend.length]
    low: 300
    high: 450
    unit: mm

  # Cut-off of the admission (heater -> expansion space): the hot level, as rise from its rest level,
  # at which the admission closes on the way down.  0 mm: admission over the whole upper half-stroke;
  # 40 mm: early cut-off (the initial displacement puts the hot level at +40 mm).  The rig has 20 mm.
  - name: admission_close_level
    paths: [valves.admission.close.level]
    low: 0
    high: 40
    unit: mm

  # Closing of the exhaust on the way up (hot level as rise from rest): -20 mm closes it early (more
  # recompression of the residual gas), +20 mm late.  The rig has 0 mm.
  - name: exhaust_close_level
    paths: [valves.exhaust.close.level]
    low: -20
    high: 20
    unit: mm

  # Delay of the exhaust opening after the bottom of the hot branch (actuator lag): 0-10 ms, against a
  # period of about 180 ms.  The rig has 0 ms.
  - name: exhaust_open_delay
    paths: [valves.exhaust.open.delay]
    low: 0
    high: 10
    unit: ms
