# English phones of the MOCHA-TIMIT and mngu0 label files (the Edinburgh lexicon's set:
# ii, iy, @, @@, uu, ...), as in MOCHA fsew0_001.lab. Case-insensitive. Same English visemes
# as en_arpabet (docs/INVENTORY.md).
name: en_mocha
language: en
case: lower
consonants:
  p: {description: bilabial plosives and nasal, phones: [p, b, m]}
  f: {description: labiodental fricatives, phones: [f, v]}
  th: {description: dental fricatives, phones: [th, dh]}
  t: {description: alveolar plosives and nasal, phones: [t, d, n]}
  s: {description: alveolar fricatives, phones: [s, z]}
  sh: {description: postalveolar fricatives, phones: [sh, zh]}
  k: {description: velar plosives and nasal, phones: [k, g, ng]}
  l: {description: lateral approximant, phones: [l]}
  r: {description: rhotic approximant, phones: [r]}
  w: {description: labio-velar approximant, phones: [w]}
  j: {description: palatal approximant, phones: [y, j]}
vowels:
  i: {description: "FLEECE ii and happY iy", phones: [ii, iy]}
  ih: {description: "KIT i", phones: [i]}
  e: {description: "close-mid front, the onset of FACE ei", phones: []}
  eh: {description: "DRESS e", phones: [e]}
  ae: {description: "TRAP a", phones: [a]}
  a: {description: "open front-central, the onset of PRICE ai and MOUTH au", phones: []}
  aa: {description: "BATH/PALM aa", phones: [aa]}
  ao: {description: "LOT o (rounded, British)", phones: [o]}
  ah: {description: "STRUT uh", phones: [uh]}
  o: {description: "THOUGHT oo", phones: [oo]}
  uh: {description: "FOOT u", phones: [u]}
  u: {description: "GOOSE uu", phones: [uu]}
  er: {description: "NURSE @@", phones: ["@@"]}
  schwa: {description: "schwa @", phones: ["@"]}
split:
  ei: [e, ih]
  ai: [a, ih]
  au: [a, uh]
  oi: [ao, ih]
  ou: [schwa, uh]
  i@: [ih, schwa]
  e@: [eh, schwa]
  u@: [uh, schwa]
  ch: [t, sh]
  jh: [t, sh]
transparent: [h]
# breath: an inhalation between phrases; the articulators are near rest, as in a pause
pauses: [sil, breath, sp, pau, "", "_", "#"]
