# Design study (flpee study run studies/pareto_u_power_efficiency.yaml --jobs 2): the reference U-engine
# (models/u_engine.yaml), net power and thermal efficiency both maximised over five design variables of
# benchmarks/design_space_u.yaml, with at least 5 mm between each liquid level and its cylinder head and
# branch bottom over the cycle.  Every trial is one CycleEvaluator.evaluate (flpee_opt.design); a design
# without a stable cycle is infeasible (its verdict and reason are kept on the trial).  The report
# (trials.csv, pareto.csv, pareto.png, design_<n>.yaml overlays for `flpee pss --params`) is written in
# the study folder (default results/pareto_u_power_efficiency), next to the Optuna journal (journal.log:
# `optuna-dashboard results/pareto_u_power_efficiency/journal.log`).  Rerunning continues the study.
engine: ../models/u_engine.yaml
name: pareto_u_power_efficiency
description: U-engine, net power and thermal efficiency, five design variables, clearance >= 5 mm

design:
  variables:
    # tube diameter: both branches and the return bend (the rig: 40 mm)
    diameter:
      paths: [columns.main.branches.cold.diameter, columns.main.branches.hot.diameter,
              columns.main.segments.bend.diameter]
      lower: 30 mm
      upper: 50 mm
    # water level at rest in both branches (the rig: 250 mm, cylinders 450 mm)
    rest_level:
      paths: [columns.main.branches.cold.rest_level, columns.main.branches.hot.rest_level]
      lower: 200 mm
      upper: 300 mm
    # length of the return bend (the rig: 383 mm)
    bend_length:
      paths: [columns.main.segments.bend.length]
      lower: 300 mm
      upper: 450 mm
    # admission cut-off: hot level (rise from rest) at which the admission closes on the way down (the rig: 20 mm)
    admission_close_level:
      paths: [valves.admission.close.level]
      lower: 0 mm
      upper: 40 mm
    # exhaust closing on the way up (the rig: 0 mm)
    exhaust_close_level:
      paths: [valves.exhaust.close.level]
      lower: -20 mm
      upper: 20 mm

objectives:
  - {metric: net_power_w, direction: maximize}
  - {metric: efficiency, direction: maximize}

constraints:
  - {metric: min_clearance_m, min: 5 mm}     # the smallest clearance to any cylinder head or branch bottom

sampler:
  name: tpe                                  # multivariate TPE; 20 random start-up designs
  seed: 0
  options: {n_startup_trials: 20, multivariate: true}

n_trials: 300                                # the total over all workers and restarts
timeout: 15 min                              # of one run; rerun to continue
trial_timeout: 120 s                         # a design over this is pruned with verdict trial_timeout
baseline: true                               # the engine file's design is trial 0
