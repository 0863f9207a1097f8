"""Phone tokens of labelled utterances: their chain, contexts, the corpus table and the token
pattern database (docs/TOKENS.md).

A *token* is a labelled segment whose viseme is a consonant or vowel of the session's phone
set (kind ``C`` or ``V``); its target is picked at minimum motion inside it
(:mod:`pipeline.targets`). The *chain* of an utterance is the sequence of its visemes and
pauses in time order; transparent phones (/h/, glottal stop) and labels the phone set does not
know have no place in it (their time lies between their neighbours, as in
:mod:`pipeline.phonechain`).

Context of a token, searched along the chain without crossing a pause: for a consonant the
nearest vowel to the left and to the right, for a vowel the nearest consonant each side, with
their distances in chain positions.

The token pattern database holds, per context pair, P(C|V) and P(V|C) as the weighted median,
count and spread of the tokens that enter the cell. A consonant token between vowels Vl (at
distance dl) and Vr (at dr) enters P(C|Vl) with weight dr/(dl+dr) and P(C|Vr) with dl/(dl+dr):
the weights equation 1 gives those two patterns when it predicts that token, so a cell
collects each token in the share the model would attribute to it. A token with context on one
side enters that cell with weight 1; a token without context (between pauses) enters no cell,
only its viseme's median. Vowels and P(V|C) the same way. Spread: the weighted median absolute
deviation times 1.4826 (the SD for normal data).
"""

from __future__ import annotations

import numpy as np

from pipeline.inventory import PARAMETERS

PAUSE = "pause"
ROLES = ("C", "V")
MAD_TO_SD = 1.4826


# ---------------------------------------------------------------------------------------------
# one utterance


def utterance_chain(table: dict) -> dict:
    """The viseme chain of a segment table: ``viseme``, ``kind`` (C/V/pause), ``start_s``,
    ``end_s`` and ``row`` (the segment row of each chain position)."""
    rows = [i for i, k in enumerate(table["kind"]) if k in ("C", "V", "pause")]
    return {"viseme": [str(table["viseme"][i]) for i in rows],
            "kind": [str(table["kind"][i]) for i in rows],
            "start_s": np.asarray(table["start_s"], float)[rows] if rows else np.zeros(0),
            "end_s": np.asarray(table["end_s"], float)[rows] if rows else np.zeros(0),
            "row": np.asarray(rows, int)}


def _nearest(kinds: list, want: str, step: int):
    """For every position, the index of the nearest position of kind ``want`` in direction
    ``step`` (+1 right, -1 left) before a pause; -1 when none."""
    n = len(kinds)
    out = np.full(n, -1, int)
    last = -1
    order = range(n) if step < 0 else range(n - 1, -1, -1)
    for i in order:
        out[i] = last
        if kinds[i] == "pause":
            last = -1
        elif kinds[i] == want:
            last = i
    return out


def chain_contexts(kinds: list) -> dict:
    """Per chain position: ``left``, ``right`` (positions of the nearest vowel for consonants,
    nearest consonant for vowels, -1 when none before a pause) and the distances."""
    kinds = list(kinds)
    n = len(kinds)
    left = np.full(n, -1, int)
    right = np.full(n, -1, int)
    for role, other in (("C", "V"), ("V", "C")):
        lft, rgt = _nearest(kinds, other, -1), _nearest(kinds, other, +1)
        m = np.array([k == role for k in kinds], bool)
        left[m], right[m] = lft[m], rgt[m]
    pos = np.arange(n)
    return {"left": left, "right": right,
            "dist_left": np.where(left >= 0, pos - left, 0),
            "dist_right": np.where(right >= 0, right - pos, 0)}


def token_columns(table: dict, rows: list[int]) -> tuple[dict, dict]:
    """Context columns for the target rows ``rows`` of a segment table, and the chain.

    Columns (one per target row): ``token`` (0-based index among the utterance's tokens,
    -1 for rows that are not tokens), ``chain_pos``, ``left_vowel``, ``right_vowel``,
    ``left_consonant``, ``right_consonant`` (viseme ids, "" when none) and ``dist_left``,
    ``dist_right`` (chain positions to the context of the token's role, 0 when none)."""
    ch = utterance_chain(table)
    ctx = chain_contexts(ch["kind"])
    pos_of_row = {int(r): p for p, r in enumerate(ch["row"])}
    cols = {k: [] for k in ("token", "chain_pos", "left_vowel", "right_vowel",
                            "left_consonant", "right_consonant", "dist_left", "dist_right")}
    k = 0
    vis = ch["viseme"]
    for r in rows:
        p = pos_of_row.get(int(r), -1)
        kind = ch["kind"][p] if p >= 0 else ""
        if kind not in ROLES:
            for c in ("left_vowel", "right_vowel", "left_consonant", "right_consonant"):
                cols[c].append("")
            cols["token"].append(-1)
            cols["chain_pos"].append(p)
            cols["dist_left"].append(0)
            cols["dist_right"].append(0)
            continue
        lf, rt = int(ctx["left"][p]), int(ctx["right"][p])
        lv = vis[lf] if lf >= 0 else ""
        rv = vis[rt] if rt >= 0 else ""
        cols["left_vowel"].append(lv if kind == "C" else "")
        cols["right_vowel"].append(rv if kind == "C" else "")
        cols["left_consonant"].append(lv if kind == "V" else "")
        cols["right_consonant"].append(rv if kind == "V" else "")
        cols["token"].append(k)
        cols["chain_pos"].append(p)
        cols["dist_left"].append(int(ctx["dist_left"][p]))
        cols["dist_right"].append(int(ctx["dist_right"][p]))
        k += 1
    out = {c: (np.asarray(v, int) if c in ("token", "chain_pos", "dist_left", "dist_right")
               else v) for c, v in cols.items()}
    chain = {"chain_viseme": ch["viseme"], "chain_kind": ch["kind"],
             "chain_start_s": ch["start_s"], "chain_end_s": ch["end_s"]}
    return out, chain


# ---------------------------------------------------------------------------------------------
# the corpus


def utterances_from_targets(records: list[dict], norm: dict) -> list[dict]:
    """Utterances of a corpus from its targets records (``sweep``, ``status``, ``table``):
    the ok sweeps of mode ``all`` with a chain. Each: ``utterance``, ``chain`` (visemes),
    ``kind``, ``start_s``, ``end_s`` (of the chain), ``tokens`` (dict of arrays: ``pos``,
    ``viseme``, ``role``, ``phone``, ``start_s``, ``end_s``, ``flags``, ``value_<p>``
    normalised, ``raw_<p>``, ``time_<p>``, contexts)."""
    from pipeline.normalise import normalise

    out = []
    for rec in records:
        tab = rec.get("table")
        if rec.get("status") != "ok" or tab is None or "chain_viseme" not in tab:
            continue
        tok = np.asarray(tab["token"], int)
        keep = np.nonzero(tok >= 0)[0]
        t = {"pos": np.asarray(tab["chain_pos"], int)[keep],
             "token": tok[keep],
             "viseme": [tab["viseme"][i] for i in keep],
             "role": [tab["role"][i] for i in keep],
             "phone": [tab["phone"][i] for i in keep],
             "flags": [tab["flags"][i] for i in keep],
             "start_s": np.asarray(tab["seg_start_s"], float)[keep],
             "end_s": np.asarray(tab["seg_end_s"], float)[keep]}
        for c in ("left_vowel", "right_vowel", "left_consonant", "right_consonant"):
            t[c] = [tab[c][i] for i in keep]
        for c in ("dist_left", "dist_right"):
            t[c] = np.asarray(tab[c], int)[keep]
        for p in PARAMETERS:
            raw = np.asarray(tab[f"value_{p}"], float)[keep]
            t[f"raw_{p}"] = raw
            t[f"value_{p}"] = np.asarray(normalise(p, raw, norm), float) if raw.size else raw
            t[f"time_{p}"] = np.asarray(tab[f"time_{p}"], float)[keep]
        out.append({"utterance": rec["sweep"], "chain": list(tab["chain_viseme"]),
                    "kind": list(tab["chain_kind"]),
                    "start_s": np.asarray(tab["chain_start_s"], float),
                    "end_s": np.asarray(tab["chain_end_s"], float),
                    "phones": (rec.get("attrs") or {}).get("phones", ""), "tokens": t})
    return out


def token_rows(speaker: str, utts: list[dict]) -> list[dict]:
    """The corpus token table: one row per token (see docs/TOKENS.md for the columns)."""
    rows = []
    for u in utts:
        t = u["tokens"]
        chain = " ".join(u["chain"])
        for i in range(len(t["viseme"])):
            r = {"speaker": speaker, "utterance": u["utterance"], "token": int(t["token"][i]),
                 "phone": t["phone"][i], "viseme": t["viseme"][i], "role": t["role"][i],
                 "start_s": float(t["start_s"][i]), "end_s": float(t["end_s"][i]),
                 "chain_pos": int(t["pos"][i]),
                 "left_vowel": t["left_vowel"][i], "right_vowel": t["right_vowel"][i],
                 "left_consonant": t["left_consonant"][i],
                 "right_consonant": t["right_consonant"][i],
                 "dist_left": int(t["dist_left"][i]), "dist_right": int(t["dist_right"][i])}
            for p in PARAMETERS:
                r[p] = float(t[f"value_{p}"][i])
            for p in PARAMETERS:
                r[f"raw_{p}"] = float(t[f"raw_{p}"][i])
                r[f"time_{p}"] = float(t[f"time_{p}"][i])
            r["flags"] = t["flags"][i]
            r["chain"] = chain
            rows.append(r)
    return rows


# ---------------------------------------------------------------------------------------------
# token pattern database


def _wmedian(x, w):
    o = np.argsort(x)
    x, w = x[o], w[o]
    c = np.cumsum(w)
    return float(x[np.searchsorted(c, 0.5 * c[-1])])


def _context_entries(u: dict, role: str):
    """(token index, context viseme, weight) entries of one utterance's tokens of ``role``."""
    t = u["tokens"]
    lkey, rkey = ("left_vowel", "right_vowel") if role == "C" else ("left_consonant",
                                                                  "right_consonant")
    out = []
    for i, r in enumerate(t["role"]):
        if r != role:
            continue
        lv, rv = t[lkey][i], t[rkey][i]
        dl, dr = int(t["dist_left"][i]), int(t["dist_right"][i])
        if lv and rv:
            out += [(i, lv, dr / (dl + dr)), (i, rv, dl / (dl + dr))]
        elif lv or rv:
            out.append((i, lv or rv, 1.0))
    return out


def build_token_db(utts: list[dict], phoneset, params=PARAMETERS) -> dict:
    """P(C|V) and P(V|C) per parameter over the phone set's consonants x vowels: ``median``,
    ``count`` (tokens entering the cell), ``weight`` (their summed weights), ``spread``;
    NaN/0 where no token enters (a hole). Also each viseme's median and count over all its
    tokens (``viseme_median``, ``viseme_count``)."""
    C, V = list(phoneset.consonants), list(phoneset.vowels)
    ci, vi = {c: i for i, c in enumerate(C)}, {v: i for i, v in enumerate(V)}
    db = {"phones": phoneset.name, "consonants": C, "vowels": V, "params": list(params),
          "n_utterances": len(utts), "n_tokens": int(sum(len(u["tokens"]["viseme"])
                                                         for u in utts))}
    for role, key in (("C", "P_CV"), ("V", "P_VC")):
        cells: dict = {}
        for u in utts:
            t = u["tokens"]
            for i, ctx, w in _context_entries(u, role):
                tv = t["viseme"][i]
                cell = (ci.get(tv), vi.get(ctx)) if role == "C" else (ci.get(ctx), vi.get(tv))
                if None in cell:
                    continue
                cells.setdefault(cell, []).append((u, i, w))
        tabs = {}
        for p in params:
            med = np.full((len(C), len(V)), np.nan)
            spr = np.full_like(med, np.nan)
            cnt = np.zeros(med.shape, int)
            wsum = np.zeros(med.shape)
            for (a, b), entries in cells.items():
                x = np.array([e[0]["tokens"][f"value_{p}"][e[1]] for e in entries])
                w = np.array([e[2] for e in entries])
                ok = np.isfinite(x) & (w > 0)
                if not ok.any():
                    continue
                x, w = x[ok], w[ok]
                m = _wmedian(x, w)
                med[a, b] = m
                spr[a, b] = MAD_TO_SD * _wmedian(np.abs(x - m), w) if x.size > 1 else np.nan
                cnt[a, b] = int(x.size)
                wsum[a, b] = float(w.sum())
            tabs[p] = {"median": med, "count": cnt, "weight": wsum, "spread": spr}
        db[key] = tabs
    vm, vc = {}, {}
    for p in params:
        vals: dict = {}
        for u in utts:
            t = u["tokens"]
            for i, v in enumerate(t["viseme"]):
                x = t[f"value_{p}"][i]
                if np.isfinite(x):
                    vals.setdefault(v, []).append(x)
        vm[p] = {v: float(np.median(x)) for v, x in vals.items()}
        vc[p] = {v: len(x) for v, x in vals.items()}
    db["viseme_median"], db["viseme_count"] = vm, vc
    return db


def token_db_to_json(db: dict) -> dict:
    def arr(a):
        a = np.asarray(a)
        if a.dtype.kind == "f":
            return [[None if not np.isfinite(x) else float(x) for x in row] for row in a]
        return a.tolist()

    out = {k: v for k, v in db.items() if k not in ("P_CV", "P_VC")}
    out["format"] = "massy-token-db"
    for key in ("P_CV", "P_VC"):
        out[key] = {p: {s: arr(t[s]) for s in t} for p, t in db[key].items()}
    return out


def token_db_from_json(doc: dict) -> dict:
    db = dict(doc)
    for key in ("P_CV", "P_VC"):
        db[key] = {p: {s: np.array([[np.nan if x is None else x for x in row] for row in t[s]],
                                   dtype=float if s != "count" else int)
                       for s in t} for p, t in doc[key].items()}
    return db


# ---------------------------------------------------------------------------------------------
# the two reference models on utterance chains


def viseme_means(utts: list[dict], params=PARAMETERS) -> dict:
    """param -> {viseme: mean target over the tokens}; ``"_C"``/``"_V"`` the class means."""
    out = {}
    for p in params:
        vals: dict = {}
        for u in utts:
            t = u["tokens"]
            for i, v in enumerate(t["viseme"]):
                x = t[f"value_{p}"][i]
                if np.isfinite(x):
                    vals.setdefault(v, []).append(x)
                    vals.setdefault("_" + t["role"][i], []).append(x)
        out[p] = {v: float(np.mean(x)) for v, x in vals.items()}
    return out


def _lookup_mean(means: dict, viseme: str, role: str, neutral: float = 0.0) -> float:
    if viseme in means:
        return means[viseme]
    return means.get("_" + role, neutral)


def predict_means(chain: list, kinds: list, means: dict, params=PARAMETERS) -> dict:
    """Targets (param -> (L,)) of every chain position from the viseme means (pauses 0)."""
    out = {}
    for p in params:
        out[p] = np.array([0.0 if k == "pause" else _lookup_mean(means[p], v, k)
                           for v, k in zip(chain, kinds)])
    return out


def predict_patterns(chain: list, kinds: list, db: dict, means: dict,
                     params=PARAMETERS) -> dict:
    """Equation 1 on the token database for every chain position (pauses 0): a consonant's
    target is ``(dr P(C|Vl) + dl P(C|Vr)) / (dl + dr)`` over its nearest vowels (one side:
    that cell alone); a hole drops its side; no usable side: the viseme's mean."""
    ci = {c: i for i, c in enumerate(db["consonants"])}
    vi = {v: i for i, v in enumerate(db["vowels"])}
    ctx = chain_contexts(kinds)
    out = {}
    for p in params:
        T = np.zeros(len(chain))
        for n, (v, k) in enumerate(zip(chain, kinds)):
            if k == "pause":
                continue
            num = den = 0.0
            for side, dist_other in (("left", "dist_right"), ("right", "dist_left")):
                m = int(ctx[side][n])
                if m < 0:
                    continue
                if k == "C":
                    a, b, tab = ci.get(v), vi.get(chain[m]), db["P_CV"][p]["median"]
                else:
                    a, b, tab = ci.get(chain[m]), vi.get(v), db["P_VC"][p]["median"]
                if a is None or b is None or not np.isfinite(tab[a, b]):
                    continue
                other = int(ctx[dist_other][n]) if int(ctx["left" if side == "right"
                                                          else "right"][n]) >= 0 else 0
                w = float(other) if other > 0 else 1.0
                num += w * tab[a, b]
                den += w
            T[n] = num / den if den > 0 else _lookup_mean(means[p], v, k)
        out[p] = T
    return out
