"""The virtual speaker reads German sentences: the continuous mode of the demo corpus.

Read speech instead of CVCVCVCV logatomes: each sweep is one sentence, a chain of German phones
(SAMPA, as in docs/INVENTORY.md) with natural durations, pauses at phrase breaks, diphthongs,
affricates, glottal stops and /h/. The parameter tracks follow the ground-truth dominance model
(equation 2) of :mod:`pipeline.demo.simulate` over the viseme chain of the whole utterance, pauses
being the neutral position with dominance 1; geometry, head motion, noise, quantisation and
dropouts are those of the logatome demo (``simulate.simulate_sweep`` does them for both).

The prompts: :data:`SENTENCES` (hand-written), then, for larger corpora, sentences built from
the lexicon by a small grammar (determiner, adjective, plural noun, verb, adverbial; sometimes a
second clause after a comma). Utterance k is the same prompt for every speaker and seed, as in
a real corpus where every speaker reads the same list; its timing is drawn per speaker and
sweep from the sweep's own seed.

Units: the model's ideals are rescaled per corpus (affinely, pauses staying at the rest pose 0)
so that the true targets of all viseme tokens of the corpus span each parameter's range exactly,
the way the pipeline's corpus normalisation maps raw values (docs/VIRTUAL_SPEAKER.md); D is
unchanged. The pure parse-time part (:func:`sentence_rows`) is numpy-free.
"""

from __future__ import annotations

#: the sweep kind of a read utterance in the session file (segmented in the lenient mode)
UTTERANCE_KIND = "other"
CORPORA = ("logatomes", "sentences", "mixed")

#: German words in SAMPA, phones separated by spaces (``?`` glottal stop before initial vowels,
#: ``6`` vocalised r, ``:`` long vowels, diphthongs aI aU OY, affricates ts pf tS as one phone).
LEXICON = {
    # function words
    "der": "d e: 6", "die": "d i:", "das": "d a s", "dem": "d e: m", "den": "d e: n",
    "ein": "? aI n", "eine": "? aI n @", "einen": "? aI n @ n", "und": "? U n t",
    "ist": "? I s t", "im": "? I m", "am": "? a m", "mit": "m I t", "auf": "? aU f",
    "zu": "ts u:", "nach": "n a: x", "über": "? y: b 6", "vor": "f o: 6", "sehr": "z e: 6",
    "nicht": "n I C t", "ganz": "g a n ts", "dann": "d a n", "sie": "z i:", "wir": "v i: 6",
    "ich": "? I C", "es": "? E s", "noch": "n O x", "schon": "S o: n", "ja": "j a:",
    "von": "f O n", "bei": "b aI", "aus": "? aU s", "hinter": "h I n t 6",
    # nouns
    "Hund": "h U n t", "Katze": "k a ts @", "Vater": "f a: t 6", "Mutter": "m U t 6",
    "Kinder": "k I n d 6", "Straße": "S t R a: s @", "Haus": "h aU s", "Garten": "g a 6 t @ n",
    "Fisch": "f I S", "Brot": "b R o: t", "Milch": "m I l C", "Apfel": "? a pf @ l",
    "Zug": "ts u: k", "Schule": "S u: l @", "Buch": "b u: x", "Tisch": "t I S",
    "Löwe": "l 2: v @", "Vögel": "f 2: g @ l", "Tür": "t y: 6", "Stück": "S t Y k",
    "Köche": "k 9 C @", "Wasser": "v a s 6", "Licht": "l I C t", "Stadt": "S t a t",
    "Wald": "v a l t", "Berg": "b E 6 k", "Zeit": "ts aI t", "Freunde": "f R OY n d @",
    "Leute": "l OY t @", "Pferd": "pf e: 6 t", "Abend": "? a: b @ n t", "Kuchen": "k u: x @ n",
    "Sonne": "z O n @", "Regen": "R e: g @ n", "Hütte": "h Y t @", "Löffel": "l 9 f @ l",
    "Suppe": "z U p @", "Männer": "m E n 6", "Frauen": "f R aU @ n", "Hunde": "h U n d @",
    "Katzen": "k a ts @ n", "Lehrer": "l e: R 6", "Nachbarn": "n a x b a: 6 n",
    "Mädchen": "m E: t C @ n", "Jungen": "j U N @ n", "Bauern": "b aU 6 n",
    "Musik": "m u z i: k", "Glück": "g l Y k", "Deutsch": "d OY tS", "Quatsch": "k v a tS",
    "Schiff": "S I f", "Meer": "m e: 6", "Himmel": "h I m @ l", "Feuer": "f OY 6",
    "Blumen": "b l u: m @ n", "Bäume": "b OY m @",
    # verbs (third person singular and plural)
    "läuft": "l OY f t", "sieht": "z i: t", "kauft": "k aU f t", "bringt": "b R I N t",
    "liest": "l i: s t", "schreibt": "S R aI p t", "fährt": "f E: 6 t", "kocht": "k O x t",
    "spielt": "S p i: l t", "trinkt": "t R I N k t", "isst": "? I s t", "geht": "g e: t",
    "kommt": "k O m t", "sucht": "z u: x t", "findet": "f I n d @ t", "malt": "m a: l t",
    "zeigt": "ts aI k t", "hört": "h 2: 6 t", "scheint": "S aI n t", "fällt": "f E l t",
    "schläft": "S l E: f t", "lacht": "l a x t", "wartet": "v a 6 t @ t", "tanzt": "t a n ts t",
    "laufen": "l aU f @ n", "singen": "z I N @ n", "spielen": "S p i: l @ n",
    "kochen": "k O x @ n", "lachen": "l a x @ n", "schlafen": "S l a: f @ n",
    "essen": "? E s @ n", "trinken": "t R I N k @ n", "lesen": "l e: z @ n",
    "schreiben": "S R aI b @ n", "warten": "v a 6 t @ n", "tanzen": "t a n ts @ n",
    "fahren": "f a: R @ n", "kommen": "k O m @ n", "fliegen": "f l i: g @ n",
    "suchen": "z u: x @ n", "rufen": "R u: f @ n", "bauen": "b aU @ n",
    "pflücken": "pf l Y k @ n", "zählen": "ts E: l @ n",
    # adjectives and adverbs
    "große": "g R o: s @", "kleine": "k l aI n @", "alte": "? a l t @", "neue": "n OY @",
    "schöne": "S 2: n @", "rote": "R o: t @", "müde": "m y: d @", "gute": "g u: t @",
    "warme": "v a 6 m @", "kalte": "k a l t @", "frische": "f R I S @",
    "großen": "g R o: s @ n", "kleinen": "k l aI n @ n", "alten": "? a l t @ n",
    "neuen": "n OY @ n", "müden": "m y: d @ n", "lustigen": "l U s t I g @ n",
    "fröhlichen": "f R 2: l I C @ n", "jungen": "j U N @ n", "hungrigen": "h U N R I g @ n",
    "schnell": "S n E l", "langsam": "l a N z a: m", "heute": "h OY t @",
    "morgen": "m O 6 g @ n", "gern": "g E 6 n", "oft": "? O f t", "immer": "? I m 6",
    "leise": "l aI z @", "draußen": "d R aU s @ n", "wieder": "v i: d 6",
    "zusammen": "ts u z a m @ n", "hier": "h i: 6", "laut": "l aU t", "früh": "f R y:",
    "spät": "S p E: t", "hell": "h E l", "dunkel": "d U N k @ l", "süß": "z y: s",
    "gut": "g u: t", "kalt": "k a l t", "viel": "f i: l", "wenig": "v e: n I C",
}

#: Hand-written prompts (orthographic words of :data:`LEXICON`; ``,`` is a phrase break).
SENTENCES = (
    "Der Hund läuft schnell über die Straße.",
    "Die Katze trinkt heute Milch.",
    "Am Abend liest der Vater ein Buch.",
    "Die Mutter kocht eine warme Suppe.",
    "Die Kinder spielen draußen im Garten.",
    "Der alte Löwe schläft, und die Vögel singen.",
    "Ein Pferd steht vor dem Haus.",
    "Der Zug kommt immer zu spät.",
    "Die Sonne scheint, aber es ist kalt.",
    "Ich esse gern frische Fische mit Brot.",
    "Die Köche bringen den Kuchen.",
    "Im Wald ist es dunkel und leise.",
    "Das Mädchen pflückt schöne Blumen.",
    "Der Regen fällt auf die Hütte.",
    "Wir zählen die Stücke noch einmal.",
    "Die Nachbarn bauen ein neues Haus.",
    "Die Freunde tanzen zusammen, und alle lachen.",
    "Der Lehrer schreibt an die Tafel.",
    "Das Schiff fährt über das Meer.",
    "Die Leute hören laute Musik.",
    "Hinter dem Berg ist der Himmel hell.",
    "Das Feuer ist warm, die Suppe ist heiß.",
    "Die Bauern rufen die Hunde.",
    "Der Apfel ist süß, der Löffel ist kalt.",
    "Die Jungen suchen den kleinen Fisch.",
    "Es ist schon spät, wir fahren nach Hause.",
    "Die Frauen trinken Wasser aus dem Glas.",
    "Viel Glück, sagt der Vater.",
    "Die Männer sprechen Deutsch, und die Kinder lachen.",
    "Das ist Quatsch, sagt die Mutter.",
)

#: extra words of the hand-written prompts (not used by the grammar)
LEXICON.update({
    "steht": "S t e: t", "aber": "? a: b 6", "esse": "? E s @", "Fische": "f I S @",
    "pflückt": "pf l Y k t", "Stücke": "S t Y k @", "einmal": "? aI n m a: l",
    "neues": "n OY @ s", "alle": "? a l @", "an": "? a n", "Tafel": "t a: f @ l",
    "hören": "h 2: R @ n", "laute": "l aU t @", "warm": "v a 6 m", "heiß": "h aI s",
    "Hause": "h aU z @", "Glas": "g l a: s", "sagt": "z a: k t",
    "sprechen": "S p R E C @ n", "bringen": "b R I N @ n",
})

#: the grammar of generated prompts: die + adjective + plural noun + plural verb + adverbial
_G_ADJ = ("großen", "kleinen", "alten", "neuen", "müden", "lustigen", "fröhlichen", "jungen",
          "hungrigen")
_G_NOUN = ("Kinder", "Leute", "Freunde", "Vögel", "Katzen", "Hunde", "Köche", "Lehrer",
           "Männer", "Frauen", "Nachbarn", "Mädchen", "Jungen", "Bauern")
_G_VERB = ("laufen", "singen", "spielen", "kochen", "lachen", "schlafen", "essen", "trinken",
           "lesen", "schreiben", "warten", "tanzen", "fahren", "kommen", "fliegen", "suchen",
           "rufen", "bauen", "zählen")
_G_ADV = ("heute", "morgen", "oft", "immer", "gern", "draußen", "zusammen", "wieder", "hier",
          "schnell", "langsam", "leise", "laut", "früh", "spät", "viel", "wenig",
          "im Garten", "im Wald", "auf der Straße", "vor dem Haus", "nach der Schule",
          "mit dem Vater", "bei der Mutter", "hinter dem Berg", "über dem Meer",
          "sehr leise", "ganz schnell", "nicht gern", "am Abend")

#: mean phone durations (s) at the normal rate, by class; see :func:`phone_class`
DURATION_S = {"plosive": 0.070, "nasal": 0.065, "fricative": 0.085, "r": 0.055,
              "lateral": 0.060, "h": 0.060, "glottal": 0.045, "affricate": 0.120,
              "long": 0.130, "short": 0.075, "schwa": 0.050, "er": 0.070, "diphthong": 0.160}
#: ``min_transition_s``, ``keep_hold_fraction``: articulator movements between two targets last
#: at least 80 ms where the holds allow (each hold keeping its central 30 %); see
#: :func:`simulate_utterance`
SENTENCE_TIMING = {"jitter_sd": 0.15, "rate": (0.85, 1.15), "final_lengthening": 1.3,
                   "min_phone_s": 0.030, "break_s": (0.15, 0.30), "rest_s": (0.35, 0.45),
                   "min_transition_s": 0.080, "keep_hold_fraction": 0.3}
PAUSE_LABEL = "_"
#: the generated prompts' own seed: the prompt list is the same for every demo seed and speaker
PROMPT_SEED = 15


def phone_class(phone: str) -> str:
    """Duration class of a German SAMPA phone of :data:`LEXICON`."""
    if phone in ("aI", "aU", "OY"):
        return "diphthong"
    if phone in ("ts", "pf", "tS", "dZ"):
        return "affricate"
    if phone == "?":
        return "glottal"
    if phone == "h":
        return "h"
    if phone.endswith(":"):
        return "long"
    if phone == "@":
        return "schwa"
    if phone == "6":
        return "er"
    if phone in ("a", "E", "I", "O", "U", "Y", "9", "e", "i", "o", "u", "y", "2"):
        return "short"
    if phone in ("p", "t", "k", "b", "d", "g"):
        return "plosive"
    if phone in ("m", "n", "N"):
        return "nasal"
    if phone in ("R", "r"):
        return "r"
    if phone == "l":
        return "lateral"
    return "fricative"


def _words(text: str) -> list[list[str]]:
    """Phrases of a prompt: lists of words, split at commas; final punctuation dropped."""
    phrases = []
    for part in text.replace(".", "").replace("?", "").replace("!", "").split(","):
        words = part.split()
        if words:
            phrases.append(words)
    return phrases


def prompt_phones(text: str) -> list[list[list[str]]]:
    """SAMPA phones of a prompt: phrases -> words -> phones. Raises ValueError naming a word
    missing from :data:`LEXICON`."""
    out = []
    for phrase in _words(text):
        ws = []
        for w in phrase:
            sampa = LEXICON.get(w) or LEXICON.get(w[:1].lower() + w[1:])  # sentence-initial
            if sampa is None:
                raise ValueError(f"prompt {text!r}: the word {w!r} is not in the lexicon")
            ws.append(sampa.split())
        out.append(ws)
    return out


def generated_prompt(k: int) -> str:
    """Prompt k of the generated list (deterministic; numpy-free)."""
    import random

    r = random.Random(PROMPT_SEED * 1_000_003 + int(k))

    def clause():
        return (f"die {r.choice(_G_ADJ)} {r.choice(_G_NOUN)} {r.choice(_G_VERB)} "
                f"{r.choice(_G_ADV)}")

    text = clause()
    if r.random() < 0.35:
        text += ", und " + clause()
    return text[0].upper() + text[1:] + "."


def prompt(k: int) -> str:
    """Utterance k of the corpus: the hand-written prompts first, then generated ones."""
    return SENTENCES[k] if k < len(SENTENCES) else generated_prompt(k - len(SENTENCES))


def corpus_kind(demo_cfg: dict) -> str:
    c = demo_cfg.get("corpus", "logatomes") or "logatomes"
    if c not in CORPORA:
        raise ValueError(f"demo.corpus: {c!r} is not one of {list(CORPORA)}")
    return c


def sentence_rows(demo_cfg: dict) -> list[dict]:
    """The utterance sweeps of the plan (parse time, no I/O): ids ``s001`` ..., the prompt's
    SAMPA phones as ``phones`` (``_`` at phrase breaks) and the text as ``comment``."""
    if corpus_kind(demo_cfg) == "logatomes":
        return []
    n = int(demo_cfg.get("utterances", len(SENTENCES)) or len(SENTENCES))
    rows = []
    for k in range(n):
        text = prompt(k)
        phones = " _ ".join(" ".join(p for w in phrase for p in w)
                            for phrase in prompt_phones(text))
        rows.append({"id": f"s{k + 1:03d}", "kind": UTTERANCE_KIND, "utterance": k,
                     "text": text, "phones": phones, "comment": text})
    return rows


# ---------------------------------------------------------------------------------------------
# timing and tracks of one utterance


def utterance_phones(text: str, rng) -> list[tuple[str, float, str]]:
    """``(phone, duration_s, word)`` of a read prompt, rest and pauses included (label ``_``).

    Class mean durations (:data:`DURATION_S`) times a speaking rate per utterance, times
    log-normal jitter per phone, the last word of each phrase lengthened; pauses at commas and
    rest before and after (:data:`SENTENCE_TIMING`).
    """
    import numpy as np

    tm = SENTENCE_TIMING
    rate = rng.uniform(*tm["rate"])
    out = [(PAUSE_LABEL, float(rng.uniform(*tm["rest_s"])), "")]
    phrases = prompt_phones(text)
    words = _words(text)
    for pi, (phrase, wtext) in enumerate(zip(phrases, words)):
        if pi > 0:
            out.append((PAUSE_LABEL, float(rng.uniform(*tm["break_s"])), ""))
        for wi, (w, wt) in enumerate(zip(phrase, wtext)):
            final = tm["final_lengthening"] if wi == len(phrase) - 1 else 1.0
            base = np.array([DURATION_S[phone_class(p)] for p in w])
            d = base * rate * final * np.exp(tm["jitter_sd"] * rng.standard_normal(len(w)))
            d = np.maximum(d, tm["min_phone_s"])
            out += [(p, float(x), wt) for p, x in zip(w, d)]
    out.append((PAUSE_LABEL, float(rng.uniform(*tm["rest_s"])), ""))
    return out


def utterance_chain(phones):
    """The viseme chain (:class:`pipeline.phonechain.VisemeChain`) of ``(phone, dur, ...)``."""
    from pipeline.phonechain import viseme_chain

    return viseme_chain([(p[0], p[1]) for p in phones], source="<virtual speaker>")


def true_targets(visemes, model: dict) -> dict:
    """Equation 2 over a viseme chain with the model's I and D (pauses neutral, D = 1):
    ``{param: (n_visemes,)}``, unclipped (the truth)."""
    from pipeline.synthesize import dominance_chain_targets

    return dominance_chain_targets(list(visemes), {p: m["I"] for p, m in model.items()},
                                   {p: m["D"] for p, m in model.items()})


def simulate_utterance(row: dict, model: dict, rng, fs_hz: float, hold_fraction: float):
    """Timing, tokens and true tracks of one utterance sweep.

    Returns ``(t_s, params, phones, tokens, words)``: sample times (s), ``{param: (n,)}`` true
    normalised tracks, the phone intervals ``[(start, end, label)]`` (the TextGrid), the viseme
    tokens (dict of arrays: viseme, phone, phone_index, start_s, end_s, and ``target_<param>``)
    and the word intervals.

    Each target is held over the centred ``hold_fraction`` of its viseme and the tracks move
    along smoothsteps between holds, as in the logatome corpus; but read speech has phones of
    30-60 ms, between whose holds a smoothstep would last only 20-25 ms, far faster than lips,
    jaw or tongue move: in articulograph recordings of speech a single lip or jaw movement
    between a consonant's and a vowel's position takes of the order of 100 ms. So every
    parameter's transition between two different targets lasts at least
    ``SENTENCE_TIMING["min_transition_s"]`` (80 ms, the fast end), lengthened about its
    centre into the neighbouring holds (:func:`pipeline.trajectory.lengthen_transitions`),
    each hold keeping its central ``keep_hold_fraction`` (30 %): every token still holds its
    true target (``target_<param>``) at the middle of its interval. Steps of 20-25 ms would
    also make the pipeline's 20 Hz articulator low-pass ring, and the measured targets of
    short tokens would carry that ringing.
    """
    import numpy as np

    from pipeline.inventory import PARAMETERS
    from pipeline.trajectory import hold_intervals, lengthen_transitions, track

    phones = utterance_phones(row["text"], rng)
    dur = np.array([p[1] for p in phones])
    edges = np.concatenate([[0.0], np.cumsum(dur)])
    n = int(np.ceil(edges[-1] * fs_hz))
    edges[-1] = n / fs_hz  # the last rest ends with the last sample
    phones = [(p[0], float(edges[i + 1] - edges[i]), p[2]) for i, p in enumerate(phones)]
    chain = utterance_chain(phones)
    T = true_targets(chain.visemes, model)
    t_s = np.arange(n) / fs_hz
    hs, he = hold_intervals(chain.start_s, chain.end_s, hold_fraction)
    tm = SENTENCE_TIMING
    params = {p: track(t_s, *lengthen_transitions(hs, he, T[p], tm["min_transition_s"],
                                                  tm["keep_hold_fraction"]), T[p])
              for p in PARAMETERS}
    intervals = [(float(edges[i]), float(edges[i + 1]), p[0]) for i, p in enumerate(phones)]
    tokens = {"viseme": list(chain.visemes),
              "phone": [phones[i][0] for i in chain.phone_index],
              "phone_index": np.asarray(chain.phone_index, int),
              "start_s": np.asarray(chain.start_s, float),
              "end_s": np.asarray(chain.end_s, float)}
    tokens.update({f"target_{p}": np.asarray(T[p], float) for p in PARAMETERS})
    words = []
    for i, p in enumerate(phones):  # consecutive phones of one word form its interval
        if not p[2]:
            continue
        if words and words[-1][2] == p[2] and words[-1][3] == i - 1:
            words[-1] = (words[-1][0], float(edges[i + 1]), p[2], i)
        else:
            words.append((float(edges[i]), float(edges[i + 1]), p[2], i))
    return t_s, params, intervals, tokens, [(a, b, w) for a, b, w, _ in words]


# ---------------------------------------------------------------------------------------------
# the corpus model


def corpus_model(model: dict, plan: list[dict]) -> dict:
    """The logatome ground-truth model with its ideals rescaled for this corpus.

    For each parameter but LLipR (whose targets are exactly 0/1 anyway) the ideals map as
    ``I' = a I + b`` (pauses stay at 0, the rest pose) with ``a > 0`` chosen so that the true
    targets of every viseme token of the corpus (utterance tokens, and the third syllable's C
    and V of its logatomes) span the parameter's range exactly: min 0 and max 1, or -1 and 1.
    Targets are linear in (a, b) (``T = a A + b B``, with A the targets of I and B those of
    I = 1, pauses 0), so the extremes are found by a few 2 x 2 solves. P_CV, P_VC are
    recomputed; ``rescale`` composes the logatome map with this one.
    """
    import numpy as np

    from pipeline.dominance import dominance_targets
    from pipeline.inventory import PARAM_RANGE, PAUSE
    from pipeline.demo.simulate import PATTERN_IDS, pattern_chain

    chains = []
    for r in plan:
        if r["kind"] == UTTERANCE_KIND:
            # the rest before and after, and the phrase breaks ("_" in phones), are pauses
            phones = [(p, 0.1) for p in [PAUSE_LABEL] + r["phones"].split() + [PAUSE_LABEL]]
            chains.append(list(utterance_chain(phones).visemes))
    pats = sorted({r["pattern"] for r in plan if r["kind"] == "pattern"})
    out = {}
    ones = {p: {**m, "I": np.ones_like(m["I"])} for p, m in model.items()}
    A_all, B_all = {}, {}
    for vis in chains:
        keep = np.array([v != PAUSE for v in vis])
        ta, tb = true_targets(vis, model), true_targets(vis, ones)
        for p in model:
            A_all.setdefault(p, []).append(ta[p][keep])
            B_all.setdefault(p, []).append(tb[p][keep])
    if pats:
        pc = np.stack([pattern_chain(x) for x in pats])
        for p, m in model.items():
            A_all.setdefault(p, []).append(dominance_targets(pc, m["I"], m["D"])[:, 4:6].ravel())
            B_all.setdefault(p, []).append(np.ones(2 * len(pats)))
    allc = np.stack([pattern_chain(x) for x in PATTERN_IDS])
    for p, m in model.items():
        if p == "LLipR" or p not in A_all:
            out[p] = dict(m)
            continue
        A, B = np.concatenate(A_all[p]), np.concatenate(B_all[p])
        a, b = _span_exactly(A, B, *PARAM_RANGE[p])
        I = a * m["I"] + b
        T = dominance_targets(allc, I, m["D"])[:, 4:6]
        a0, b0 = m["rescale"]
        out[p] = {"I": I, "D": m["D"], "P_CV": T[:, 0].reshape(m["P_CV"].shape),
                  "P_VC": T[:, 1].reshape(m["P_VC"].shape),
                  "rescale": (a * a0, a * b0 + b)}
    return out


def _span_exactly(A, B, lo: float, hi: float, max_iter: int = 50):
    """(a, b) with min(a A + b B) = lo and max(...) = hi (a > 0); A, B (n,) token terms."""
    import numpy as np

    a, b = 1.0, 0.0
    seen = set()
    for _ in range(max_iter):
        T = a * A + b * B
        i, j = int(np.argmin(T)), int(np.argmax(T))
        if (i, j) in seen:
            break
        seen.add((i, j))
        M = np.array([[A[i], B[i]], [A[j], B[j]]])
        a, b = np.linalg.solve(M, [lo, hi])
    T = a * A + b * B
    if not (a > 0 and abs(T.min() - lo) < 1e-9 and abs(T.max() - hi) < 1e-9):
        raise RuntimeError(f"could not rescale the ideals to span [{lo}, {hi}] "
                           f"(a={a}, targets {T.min()}..{T.max()})")
    return float(a), float(b)
