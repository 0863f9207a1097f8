$schema: "https://json-schema.org/draft/2020-12/schema"
description: Workflow configuration (config/config.yaml); defaults here are the documented ones.
type: object
additionalProperties: false
properties:
  raw:
    type: string
    description: folder with session.yaml, or a folder of speaker folders each with one
    default: raw/demo
  derived: {type: string, default: derived}
  reports: {type: string, default: reports}
  fork_server:
    type: boolean
    default: true
    description: run jobs through one process that has the heavy modules imported (pipeline/server.py)
  sweeps_per_job:
    type: integer
    minimum: 1
    default: 1
    description: "sweeps processed by one job (rules/batches.smk): 1 = one job per sweep; more cuts Snakemake's cost per job on large corpora, and a changed sweep re-runs its whole batch (docs/WORKFLOW.md)"
  demo:
    type: object
    additionalProperties: false
    default: {}
    properties:
      enabled: {type: boolean, default: true}
      folder: {type: string, default: raw/demo}
      speaker: {type: string, pattern: "^[A-Za-z0-9][A-Za-z0-9_.-]*$", default: demo}
      speakers: {type: integer, minimum: 1, default: 1, description: number of virtual speakers (demo_1 ...)}
      seed: {type: integer, default: 20031}
      noise_mm: {type: number, minimum: 0, default: 0.08}
      quantisation_mm: {type: number, minimum: 0, default: 0.25}
      head_motion: {type: boolean, default: true}
      dropouts: {type: boolean, default: true}
      video: {type: boolean, default: true}
      faults: {type: boolean, default: false}
      bite_plate: {type: boolean, default: false, description: add a bite-plate trial (the session reference)}
      patterns:
        description: restrict the corpus to these pattern ids (small fixtures); empty = all 135
        type: array
        items: {type: string}
        default: []
      corpus:
        description: "what the virtual speaker reads: CVCVCVCV logatomes, German sentences (continuous speech), or both (docs/VIRTUAL_SPEAKER.md)"
        enum: [logatomes, sentences, mixed]
        default: logatomes
      utterances:
        description: "number of sentence sweeps (corpus sentences or mixed): the 30 hand-written prompts first, then prompts generated from the lexicon"
        type: integer
        minimum: 1
        maximum: 9801
        default: 30
  headmotion:
    type: object
    additionalProperties: false
    default: {}
    properties:
      reference_lowpass_hz: {type: number, exclusiveMinimum: 0, default: 5.0}
      articulator_lowpass_hz: {type: number, exclusiveMinimum: 0, default: 20.0}
      filter_order: {type: integer, minimum: 1, maximum: 8, default: 4}
      rigidity_tolerance_mm: {type: number, exclusiveMinimum: 0, default: 1.0}
      max_gap_s: {type: number, minimum: 0, default: 0.05}
      reference_angle: {enum: [session_mean, bite_plate], default: session_mean}
  lipwidth:
    type: object
    additionalProperties: true
    default: {}
    properties:
      enabled: {type: boolean, default: true}
      method: {enum: [auto, mesh, colour], default: auto}
      smoothing: {enum: [none, median, savgol], default: none}
      smoothing_window: {type: integer, minimum: 1, default: 5}
      offset_check: {type: boolean, default: true}
      min_confidence: {type: number, minimum: 0, maximum: 1, default: 0.2, description: frames below it are not valid}
      min_found_fraction: {type: number, minimum: 0, maximum: 1, default: 0.5, description: fewer frames with corners -> LipW missing}
      rest_s: {type: number, exclusiveMinimum: 0, default: 0.3, description: rest at each end of a sweep for the neutral width}
      fps_tolerance: {type: number, minimum: 0, default: 0.01, description: relative frame-rate disagreement allowed}
      max_uncovered_s: {type: number, minimum: 0, default: 0.2, description: sweep time the video may miss at either end}
      mesh_every: {type: integer, minimum: 1, default: 2, description: "face-mesh net on every n-th frame, interpolated between (1: every frame; docs/LIPWIDTH.md)"}
      mesh_max_step_px: {type: number, exclusiveMinimum: 0, default: 1.5, description: "a mouth point moving more than this per frame makes the net run on the skipped frame too"}
  segments:
    type: object
    additionalProperties: true
    default: {}
    properties:
      auto_when_unlabelled: {type: boolean, default: true}
      auto_lowpass_hz: {type: number, exclusiveMinimum: 0, default: 8.0, description: "low-pass of the automatic segmentation's closure signal"}
  targets:
    type: object
    additionalProperties: true
    default: {}
    properties:
      syllable: {type: integer, minimum: 1, maximum: 4, default: 3}
      velocity_smoothing_s: {type: number, minimum: 0, default: 0.02}
      flat_tolerance: {type: number, minimum: 0, maximum: 1, default: 0.05, description: "fraction of a segment's speed range above its minimum that still counts as minimum motion"}
      core_fraction: {type: number, exclusiveMinimum: 0, maximum: 1, default: 0.8, description: central part of a segment searched for minimum motion}
      lipw_core_fraction: {type: number, exclusiveMinimum: 0, maximum: 1, default: 0.6, description: central part of a segment searched for the LipW extreme}
  fit:
    type: object
    additionalProperties: true
    default: {}
    properties:
      starts: {type: integer, minimum: 1, default: 8}
      random_search_iterations:
        type: [integer, "null"]
        minimum: 0
        default: 1000
        description: the seed's random search (baseline) budget in iterations (reproducible)
      random_search_seconds:
        type: [number, "null"]
        minimum: 0
        default: null
        description: optional time budget of the random search (stops at whichever comes first)
      seed: {type: integer, default: 7}
      ideal_margin: {type: number, minimum: 0, default: 0.25}
      eval_folds: {type: integer, minimum: 2, default: 5}
      eval_starts: {type: integer, minimum: 1, default: 2}
      abort: {type: [integer, "null"], minimum: 1}
  synthesis:
    type: object
    additionalProperties: true
    default: {}
    properties:
      hold_fraction: {type: number, exclusiveMinimum: 0, maximum: 1, default: 0.6}
      frame_rate_hz: {type: number, exclusiveMinimum: 0, default: 100}
      hold_fraction_per_param:
        type: object
        additionalProperties: {type: number, minimum: 0, maximum: 1}
