# Sweeps in batches (config `sweeps_per_job` > 1): one job runs, for each of up to
# `sweeps_per_job` sweeps of one speaker, the command of `process_sweep` (rules/sweeps.smk)
# with that sweep's files, one after the other; `process_sweep` itself then matches no file.
# The batch declares every per-sweep output, so the rules downstream are the same. Fewer jobs:
# Snakemake pays per job in the DAG, in every scheduling round (each round looks at every
# ready job and its inputs) and at each job start; the price is that a changed sweep re-runs
# its whole batch (docs/WORKFLOW.md, "Batches of sweeps").

if SWEEPS_PER_JOB > 1:
    import types as _types

    from snakemake.io import AnnotatedString as _AnnotatedString
    from snakemake.io import apply_wildcards as _apply_wildcards
    from snakemake.utils import format as _sm_format

    #: the lip-width QA plot's caption in a batch (the per-sweep one names its wildcards)
    _BATCH_CAPTION = "../report/lipwidth_qa_batch.rst"

    def _render_sweep(speaker, sweep):
        """process_sweep's inputs, outputs, log and command for one sweep."""
        r = rules.process_sweep
        values = {"speaker": speaker, "sweep": sweep}
        wc = _types.SimpleNamespace(**values)

        def fill(x):
            if callable(x):
                return x(wc)
            if getattr(x, "flags", None):  # a file pattern with flags (ancient(), ...): kept
                # as an annotated string: a rule keeps the flags of those, not of a file
                # object of another rule
                f = _AnnotatedString(_apply_wildcards(str(x), values))
                f.flags = dict(x.flags)
                rep = f.flags.get("report")
                if rep is not None:  # a batch has no wildcards: its own caption, and the
                    # report's category filled here
                    f.flags["report"] = rep._replace(caption=_BATCH_CAPTION, **{
                        k: _apply_wildcards(getattr(rep, k), values)
                        for k in ("category", "subcategory") if getattr(rep, k)})
                return f
            # a plain pattern or string: the string alone (a new IOFile per file is dear)
            return _apply_wildcards(x, values) if isinstance(x, str) else x

        named_in = {k: fill(v) for k, v in r.input.items()}
        inputs = []
        for x in r.input:
            v = fill(x)
            inputs += [str(p) for p in v] if isinstance(v, (list, tuple)) else [str(v)]
        # the rule's own outputs: the proxy's (rules.x.output) have lost their flags (report())
        outputs = {k: fill(v) for k, v in r.rule.output.items()}
        params = {k: fill(v) for k, v in r.params.items()}
        log = str(fill(r.log[0]))
        cmd = _sm_format(r.rule.shellcmd, wildcards=wc,
                         input=_types.SimpleNamespace(**named_in),
                         output=_types.SimpleNamespace(**{k: str(v) for k, v in outputs.items()}),
                         params=_types.SimpleNamespace(**params), log=log, threads=1)
        # the targets file first: Snakemake finds a requested file's producer by matching the
        # rule's outputs in order, compiling each one's regex the first time (about 1 ms
        # each), and the targets are the file of a sweep that most rules ask for
        ordered = [outputs["targets"]] + [v for k, v in outputs.items() if k != "targets"]
        return inputs, ordered, cmd, log

    for _spk in SPEAKERS:
        _ids = SWEEPS[_spk]
        for _first in range(0, len(_ids), SWEEPS_PER_JOB):
            _batch = _ids[_first:_first + SWEEPS_PER_JOB]
            _parts = [_render_sweep(_spk, _sw) for _sw in _batch]
            _n = len(BATCH_NAMES) + 1
            BATCH_NAMES.append(f"process_sweeps_{_n}")

            rule:
                name:
                    f"process_sweeps_{_n}"
                input:
                    list(dict.fromkeys(f for p in _parts for f in p[0])),
                output:
                    # stage by stage: every sweep's targets, then the other stages (above)
                    [p[1][i] for i in range(len(_parts[0][1])) for p in _parts],
                params:
                    # bound now (the shell line is evaluated when the job runs, after the loop)
                    commands="\n".join(p[2] for p in _parts),
                    sweeps=" ".join(_batch),
                    speaker=_spk,
                conda:
                    "../envs/pipeline.yaml"
                log:
                    # each sweep's own log too: Snakemake makes their folders (the sweeps'
                    # commands write into them) and keeps them when the batch fails
                    batch=f"logs/{_spk}/batches/{_batch[0]}-{_batch[-1]}.log",
                    **{f"sweep{_i}": p[3] for _i, p in enumerate(_parts)},
                threads: 1
                resources:
                    mem_mb=1000,
                    runtime=10 * len(_batch),
                shell:
                    "bash -euo pipefail -c {params.commands:q}"
                    " && echo {params.sweeps:q} > {log.batch:q}"
