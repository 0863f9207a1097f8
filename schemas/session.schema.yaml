$schema: "https://json-schema.org/draft/2020-12/schema"
description: >
  A recording session (session.yaml in a raw folder): one speaker, one device, the coil map,
  calibration constants and the list of sweeps. Paths are relative to the session's folder.
type: object
required: [speaker, format, channels, sweeps]
additionalProperties: false
properties:
  speaker: {type: string, pattern: "^[A-Za-z0-9][A-Za-z0-9_.-]*$"}
  format:
    enum: [ag100, est, pos, ndi_tsv, mview, ssff]
  sample_rate_hz: {type: number, exclusiveMinimum: 0}
  phones:
    description: >
      phone set of the labels: de_sampa (German SAMPA/IPA), en_arpabet (ARPAbet with stress
      digits), en_mocha (MOCHA/mngu0 labels), or a phone set .yaml in the session folder
      (docs/INVENTORY.md)
    type: string
    default: de_sampa
  channels:
    description: source channel (number or name) -> coil role
    type: object
    additionalProperties: {type: string}
  format_options:
    description: reader-specific options (see docs/FORMATS.md)
    type: object
    default: {}
  axes:
    description: for 3D formats, which signed source axis is anterior (x) and superior (y)
    type: object
    properties:
      x: {type: string, pattern: "^[+-]?[xyz]$"}
      y: {type: string, pattern: "^[+-]?[xyz]$"}
    additionalProperties: false
  calibration:
    description: per-speaker constants of equations 3a-e (seed values as defaults)
    type: object
    additionalProperties: false
    default: {}
    properties:
      lip_jaw: {type: number, default: 1.06}
      llipr_shift_cm: {type: number, default: 2.0, description: "eq. 3c works in cm, as the seed did"}
      llipr_threshold_cm2: {type: number, default: 1.4}
      tip_jaw: {type: number, default: 0.925}
      dorsum_jaw: {type: number, default: 0.581}
  video:
    type: object
    additionalProperties: false
    default: {}
    properties:
      fps: {type: number, exclusiveMinimum: 0, default: 25.0}
      offset_s: {type: number, default: 0.0, description: EMA time of the video's first frame}
      face_box: {type: array, items: {type: integer}, minItems: 4, maxItems: 4}
  reference:
    type: object
    additionalProperties: false
    default: {}
    properties:
      bite_plate: {type: [string, "null"], default: null}
  sweeps:
    type: array
    minItems: 1
    items:
      type: object
      required: [id]
      additionalProperties: false
      properties:
        id: {type: string, minLength: 1}
        kind: {enum: [pattern, rest, bite_plate, other], default: pattern}
        pattern: {type: string, description: "pattern id <consonant>-<vowel>, e.g. p-a"}
        phones: {type: string, description: the prompted phones, SAMPA, space separated}
        file: {type: string, description: primary data file (not for ag100)}
        study: {type: string, description: "AG100 study name (file prefix); default format_options.study"}
        number: {type: integer, minimum: 1, maximum: 99, description: AG100 sweep number NN}
        labels: {type: string, description: TextGrid, .lab or none}
        video: {type: string}
        comment: {type: string}
