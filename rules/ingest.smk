# Per sweep: raw files -> canonical sweep -> head-motion corrected sweep.


rule ingest:
    input:
        raw_inputs,
    output:
        f"{DERIVED}/{{speaker}}/ingest/{{sweep}}.h5",
    params:
        session=session_file,
    log:
        "logs/{speaker}/ingest/{sweep}.log",
    threads: 1
    resources:
        mem_mb=500,
        runtime=5,
    shell:
        "{PY} ingest --session {params.session:q} --sweep {wildcards.sweep:q}"
        " --out {output:q} > {log:q} 2>&1"


def reference_inputs(wc):
    """The ingested sweeps that set the session's reference angle (bite plate or rest trials)."""
    path, sess, rows = SESSIONS[wc.speaker]
    bite = sess.doc.get("reference", {}).get("bite_plate")
    kinds = ["bite_plate"] if config["headmotion"]["reference_angle"] == "bite_plate" else ["rest", "bite_plate"]
    chosen = [r["sweep"] for r in rows if r["kind"] in kinds]
    if bite:
        from pipeline.session import safe_sweep_id

        chosen = [safe_sweep_id(bite)]
    return [f"{DERIVED}/{wc.speaker}/ingest/{s}.h5" for s in chosen]


rule reference_frame:
    input:
        reference_inputs,
    output:
        f"{DERIVED}/{{speaker}}/reference.json",
    params:
        options=lambda wc: opts("headmotion"),
    log:
        "logs/{speaker}/reference_frame.log",
    threads: 1
    resources:
        mem_mb=500,
        runtime=5,
    shell:
        "{PY} headcorrect --reference-only --inputs {input:q} --out {output:q}"
        " --options {params.options:q} > {log:q} 2>&1"


rule headcorrect:
    input:
        sweep=f"{DERIVED}/{{speaker}}/ingest/{{sweep}}.h5",
        reference=f"{DERIVED}/{{speaker}}/reference.json",
    output:
        h5=f"{DERIVED}/{{speaker}}/headcorrect/{{sweep}}.h5",
        qc=f"{DERIVED}/{{speaker}}/headcorrect/{{sweep}}.qc.json",
    params:
        options=lambda wc: opts("headmotion"),
    log:
        "logs/{speaker}/headcorrect/{sweep}.log",
    threads: 1
    resources:
        mem_mb=500,
        runtime=5,
    shell:
        "{PY} headcorrect --sweep-file {input.sweep:q} --reference {input.reference:q}"
        " --out {output.h5:q} --qc {output.qc:q} --options {params.options:q} > {log:q} 2>&1"
