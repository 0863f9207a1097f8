"""The report's section on labelled utterances: tokens, unmapped labels, the token pattern
database's counts per cell, the chain fit and the evaluation by utterance."""

from __future__ import annotations

import json
from pathlib import Path

from pipeline.inventory import PARAMETERS


def _load(path):
    try:
        return json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def _counts_table(db: dict, key: str, esc) -> str:
    """Tokens per cell (the counts of the first parameter: every parameter of a token enters
    the same cells; a parameter with NaN targets may have fewer)."""
    tab = db.get(key, {}).get(PARAMETERS[1]) or next(iter(db.get(key, {}).values()), None)
    if tab is None:
        return ""
    cnt = tab["count"]
    C, V = db["consonants"], db["vowels"]
    head = "<tr><th>C \\ V</th>" + "".join(f"<th>{esc(v)}</th>" for v in V) + "</tr>"
    body = []
    for i, c in enumerate(C):
        cells = "".join(f'<td class="{"hole" if not cnt[i][j] else ""}">'
                        f'{cnt[i][j] if cnt[i][j] else ""}</td>' for j in range(len(V)))
        body.append(f"<tr><th>{esc(c)}</th>{cells}</tr>")
    return f'<table class="list counts">{head}{"".join(body)}</table>'


def token_section_html(derived, reports, speaker: str) -> str:
    """HTML of the section, or "" when the speaker has no labelled utterances."""
    from markupsafe import Markup
    from markupsafe import escape as esc

    from pipeline.reporting.report import fmt, png_file_to_data_uri, render

    def _table(headers, rows, cls):  # cells are escaped HTML already
        return render("table.html.j2", headers=headers, cls=cls,
                      rows=[[Markup(c) if isinstance(c, str) else c for c in r] for r in rows])

    def _img(uri, alt):
        return render("img.html.j2", uri=uri, alt=alt)
    from pipeline.uttereval import literature_lines

    d = Path(derived) / speaker
    db = _load(d / "token_db.json")
    if db is None:
        return ""
    parts = ["<h3>Labelled utterances: tokens</h3>",
             f"<p>{db.get('n_tokens', 0)} tokens in {db.get('n_utterances', 0)} utterances, "
             f"phone set <code>{esc(db.get('phones', ''))}</code>. Token table: "
             f"<code>{esc(str(d / 'tokens.csv'))}</code>.</p>"]
    sweeps = db.get("sweeps", [])
    if not db.get("n_tokens"):
        # the segment step's reason for a sweep without labels says "no labels"
        unlabelled = sum("no labels" in (s.get("reason") or "") for s in sweeps)
        text = "No tokens."
        if unlabelled:
            text += (f" {unlabelled} of {len(sweeps)} labelled-utterance sweeps have no phone "
                     "labels (no labels file, no phone annotations in the recording): there "
                     "is nothing to cut into tokens. Their head correction and parameters do "
                     "not need labels and are made as for any sweep.")
        if unlabelled < len(sweeps):
            text += " The reasons of the other sweeps are in the table."
        parts.append(f'<p class="missing">{esc(text)}</p>')
    rows = []
    for s in sweeps:
        rows.append([esc(s["sweep"]), esc(s["status"]), s.get("n_tokens", 0),
                     esc(" ".join(s.get("unmapped", [])) or "-"), esc(s.get("reason", ""))])
    if rows:
        parts.append("<p>Per sweep: labels that map to no viseme of the phone set are listed "
                     "(they get no target and no place in the chain).</p>")
        parts.append(_table(["sweep", "status", "tokens", "unmapped labels", "reason"], rows,
                            "list"))
    parts.append("<p>Tokens per cell of the token pattern database (a consonant between two "
                 "vowels enters both cells, with the weights of equation 1; empty = hole). "
                 "P(C|V):</p>")
    parts.append(_counts_table(db, "P_CV", esc))
    parts.append("<p>P(V|C):</p>")
    parts.append(_counts_table(db, "P_VC", esc))

    fit = _load(d / "models" / "token_dominance.json")
    parts.append("<h3>Dominance model fitted to the utterance chains</h3>")
    if fit is None:
        parts.append('<p class="missing">models/token_dominance.json missing.</p>')
    else:
        if not fit.get("determined", True):
            parts.append(f'<p class="missing">Underdetermined: {esc(fit.get("reason", ""))}. '
                         f"The values below are not a model of this speaker.</p>")
        rows = []
        for p, r in fit["parameters"].items():
            obs = [v for v, o in r["observed"].items() if o]
            idf = [v for v in obs if r["identifiable"][v]]
            rows.append([esc(p), r["n_tokens"], fmt(r["rmse"], 4), f"{len(idf)} of {len(obs)}",
                         fmt(r["time_s"], 2)])
        parts.append(_table(["parameter", "tokens", "fit RMSE", "D identifiable", "time (s)"],
                            rows, "list"))

    ev = _load(d / "utterance_eval.json")
    parts.append("<h3>Evaluation by utterance (k-fold over utterances)</h3>")
    if ev is None:
        parts.append('<p class="missing">utterance_eval.json missing.</p>')
        return "".join(parts)
    if ev.get("reason"):
        parts.append(f'<p class="missing">Not evaluated: {esc(ev["reason"])}.</p>')
        return "".join(parts)
    parts.append(f"<p>{ev['k']} folds over {ev['n_utterances']} utterances ({ev['n_tokens']} "
                 f"tokens); no token of a held-out utterance is in its fold's training data. "
                 f"Trajectories: holds of {fmt(ev['hold_fraction'], 2)} of each viseme with "
                 f"C1 transitions, from the labelled durations, over each utterance's speech "
                 f"span. Physical units: the predictions turned back to raw units with the "
                 f"corpus normalisation (mm; LLipR cm&sup2;; LipW px).</p>")
    rows = []
    for r in ev["rows"]:
        rows.append([esc(r["param"]), esc(r["model"]), fmt(r["target_rmse"], 3),
                     fmt(r["target_rmse_phys"], 3), fmt(r["track_rmse"], 3),
                     fmt(r["track_rmse_phys"], 3), esc(r["units"]), fmt(r["track_r"], 2),
                     r["track_n"]])
    parts.append(_table(["parameter", "model", "target RMSE", "target RMSE phys",
                         "track RMSE", "track RMSE phys", "units", "track r", "samples"],
                        rows, "list"))
    lines = literature_lines(ev)
    if lines:
        parts.append("<p>In the form of the literature's figures (MOCHA fsew0: HMMs 1.945 mm "
                     "RMS, r = 0.60, with durations predicted from text, 0.872 mm with natural "
                     "state durations, Ling, Richmond &amp; Yamagishi 2010; BLSTM from phones "
                     "with their timing r = 0.81, Singh, Illa &amp; Ghosh). Theirs are coil "
                     "coordinates, ours the height parameters:</p><ul>"
                     + "".join(f"<li>{esc(x)}</li>" for x in lines) + "</ul>")
    png = Path(reports) / "figures" / speaker / "utterance_eval.png"
    if png.is_file():
        parts.append(_img(png_file_to_data_uri(png), "measured vs predicted tracks"))
    return "".join(parts)
