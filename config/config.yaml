# Workflow configuration. Validated against schemas/config.schema.yaml (defaults live there).
# Override on the command line, e.g.  snakemake all --config raw=/data/lab/speaker01

# Folder with a session.yaml, or a folder whose sub-folders each hold one (one per speaker).
raw: raw/demo
derived: derived
reports: reports
# Jobs start in a fork server that imported numpy, h5py, OpenCV... once (pipeline/jobserver/server.py).
fork_server: true
# Sweeps per job of the per-sweep chain (rules/batches.smk); 1 = one job per sweep. Large
# corpora (thousands of sweeps) run faster in batches; a changed sweep re-runs its batch.
sweeps_per_job: 1

# The virtual speaker: when enabled, the rule simulate_demo writes its corpus into demo.folder.
demo:
  enabled: true
  folder: raw/demo
  speaker: demo
  seed: 20031
  noise_mm: 0.08
  quantisation_mm: 0.25
  head_motion: true
  dropouts: true
  video: true
  faults: false
  corpus: logatomes               # logatomes (CVCVCVCV) | sentences (read German sentences) | mixed
  utterances: 30                  # sentence sweeps of sentences/mixed (30 hand-written, then generated)

headmotion:
  reference_lowpass_hz: 5.0
  articulator_lowpass_hz: 20.0
  filter_order: 4
  rigidity_tolerance_mm: 1.0
  max_gap_s: 0.05
  reference_angle: session_mean   # or bite_plate (uses the session's bite-plate trial)
  anatomy_check: true             # reject sweeps whose coils are not where a head has them

lipwidth:
  enabled: true
  method: auto                    # auto | mesh | colour
  smoothing: none                 # none | median | savgol (a 5-frame window flattens short gestures)
  smoothing_window: 5
  offset_check: true              # cross-correlate lip aperture (video vs lip coils)
  min_confidence: 0.2
  min_found_fraction: 0.5
  rest_s: 0.3                     # neutral width: rest frames at each end of the sweep
  fps_tolerance: 0.01
  max_uncovered_s: 0.2
  mesh_every: 2                   # face-mesh net on every 2nd frame, interpolated (1: every frame)
  mesh_max_step_px: 1.5           # ...but on every frame while the mouth moves faster than this

segments:
  auto_when_unlabelled: true
  auto_lowpass_hz: 8.0            # closure signal of the automatic CVCVCVCV segmentation

targets:
  syllable: 3
  velocity_smoothing_s: 0.02
  flat_tolerance: 0.05            # share of the segment's speed range counted as minimum motion
  core_fraction: 0.8              # minimum motion sought in the segment's central 80 %
  lipw_core_fraction: 0.6         # LipW extreme sought in the segment's central 60 %

fit:
  starts: 8
  random_search_iterations: 1000   # the seed's method as a baseline; an iteration budget is reproducible
  random_search_seconds: null     # optional time budget on top
  seed: 7

synthesis:
  hold_fraction: 0.6
  frame_rate_hz: 100
