# German phones in SAMPA (and IPA), the seed's inventory: 9 consonant and 15 vowel visemes.
# The mapping itself is pipeline/inventory.py (long vowels onto the short viseme, diphthongs
# and affricates split into two halves, /h/ and the glottal stop transparent); this file names
# the set and its visemes for the token path (docs/INVENTORY.md).
name: de_sampa
language: de
lookup: inventory
