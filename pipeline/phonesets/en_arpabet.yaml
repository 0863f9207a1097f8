# English phones in ARPAbet with stress digits (CMUdict, Haskins IEEE, XRMB, TIMIT-style
# labels). Labels are matched case-insensitively after the stress digit is removed; a few
# entries depend on the digit (AH0 is schwa, AH1/AH2 the strut vowel) and are listed with it.
# Visemes: docs/INVENTORY.md (English).
name: en_arpabet
language: en
case: upper
strip_stress_digits: true
consonants:
  p: {description: bilabial plosives and nasal, phones: [P, B, M, EM]}
  f: {description: labiodental fricatives, phones: [F, V]}
  th: {description: dental fricatives, phones: [TH, DH]}
  t: {description: alveolar plosives, nasal and flaps, phones: [T, D, N, EN, DX, NX]}
  s: {description: alveolar fricatives, phones: [S, Z]}
  sh: {description: postalveolar fricatives, phones: [SH, ZH]}
  k: {description: velar plosives and nasal, phones: [K, G, NG, ENG]}
  l: {description: lateral approximant, phones: [L, EL]}
  r: {description: rhotic approximant (bunched or retroflex, lips protruded), phones: [R]}
  w: {description: labio-velar approximant, phones: [W, WH]}
  j: {description: palatal approximant, phones: [Y]}
vowels:
  i: {description: "FLEECE /i/", phones: [IY]}
  ih: {description: "KIT /ɪ/", phones: [IH, IX]}
  e: {description: "close-mid front, the onset of FACE /eɪ/", phones: []}
  eh: {description: "DRESS /ɛ/", phones: [EH]}
  ae: {description: "TRAP /æ/", phones: [AE]}
  a: {description: "open front-central, the onset of PRICE /aɪ/ and MOUTH /aʊ/", phones: []}
  aa: {description: "LOT/PALM /ɑ/", phones: [AA]}
  ao: {description: "THOUGHT /ɔ/", phones: [AO]}
  ah: {description: "STRUT /ʌ/", phones: [AH1, AH2]}
  o: {description: "close-mid back rounded, the onset of GOAT /oʊ/", phones: []}
  uh: {description: "FOOT /ʊ/", phones: [UH]}
  u: {description: "GOOSE /u/", phones: [UW, UX]}
  er: {description: "NURSE and lettER /ɝ ɚ/", phones: [ER, AXR]}
  schwa: {description: "unstressed /ə/", phones: [AH0, AX, AX-H]}
split:
  EY: [e, ih]
  AY: [a, ih]
  AW: [a, uh]
  OW: [o, uh]
  OY: [ao, ih]
  CH: [t, sh]
  JH: [t, sh]
transparent: [HH, HV, Q]
pauses: [SIL, SP, SPN, PAU, H#, "#H", EPI, NS, BR, BREATH, LG, NOISE, GARBAGE, "", "_", "#", "<P>", "<SIL>"]
# TIMIT closure intervals take the viseme of their stop
aliases: {BCL: B, DCL: D, GCL: G, PCL: P, TCL: T, KCL: K}
