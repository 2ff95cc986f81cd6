"""
``auv analyze`` and ``auv bag info|reindex``: what a recorded run did, and bag repair.

``auv analyze BAG [BAG ...]`` prints the analysis of
:func:`~auv_control.analysis.bag_metrics.analyze_bag` (tracking, estimation, command,
saturation, observer, timing, events, diagnostics); with several bags, one comparison row
per bag; ``--json`` writes everything, with the flat metric keys of ``auv campaign``.
``auv bag info BAG`` lists a bag's files, state, run metadata and topics, checking the
MCAP summary and ``metadata.yaml`` against the messages actually read; ``auv bag reindex
BAG`` rebuilds the summary and ``metadata.yaml`` of a bag whose recorder was killed
(:mod:`auv_control.bag.reindex`).
"""

from __future__ import annotations

import argparse
from datetime import datetime, timezone
import json
import math
from pathlib import Path
import sys
from typing import Any, Dict, List, Optional, Sequence

from .common import CliError, guarded, table

_LEVELS = {0: 'OK', 1: 'WARN', 2: 'ERROR', 3: 'STALE'}


def register(sub: argparse._SubParsersAction) -> None:
    """Register ``auv analyze`` and ``auv bag``."""
    p = sub.add_parser('analyze', help='analyze recorded runs: tracking, estimation, effort, '
                                       'timing',
                       description='Analyze bags of auv launch or auv sim runs (complete or '
                                   'not): tracking and estimation errors matched by stamp, '
                                   'command effort, observer gain, per-topic timing, events '
                                   'and diagnostics. With several bags: one comparison '
                                   'row per bag.')
    p.add_argument('bags', nargs='+', metavar='BAG', help='bag directory (or .mcap file)')
    p.add_argument('--start', type=float, default=0.0, metavar='S',
                   help='window start, s from the first true-state stamp (default: 0)')
    p.add_argument('--end', type=float, default=None, metavar='S',
                   help='window end, s from the first true-state stamp (default: the end)')
    p.add_argument('--json', default=None, metavar='FILE',
                   help="also write the analysis as JSON (a list, one entry per bag; '-' "
                        'for stdout instead of the text)')
    p.add_argument('--plot', default=None, metavar='PNG',
                   help='also write a plot of the window (truth, reference, estimate, '
                        'commands; several bags are overlaid)')
    p.add_argument('--full', action='store_true',
                   help='with several bags, also print each full report')
    p.set_defaults(func=run_analyze)

    b = sub.add_parser('bag', help='bag tools: info, reindex',
                       description='Inspect or repair rosbag2 MCAP bags.')
    bsub = b.add_subparsers(dest='bag_command', required=True, metavar='COMMAND')
    i = bsub.add_parser('info', help='files, state, run metadata and topics of a bag',
                        description='List a bag: files, whether its writer finished it, run '
                                    'metadata, and per topic the type, message count and '
                                    'rate; checks the MCAP summary and metadata.yaml '
                                    'against the messages read.')
    i.add_argument('bag', metavar='BAG', help='bag directory (or .mcap file)')
    i.add_argument('--json', default=None, metavar='FILE',
                   help="also write the listing as JSON ('-' for stdout instead of the text)")
    i.add_argument('--check', action='store_true',
                   help='exit with status 1 if the bag is incomplete or inconsistent')
    i.set_defaults(func=run_info)
    r = bsub.add_parser('reindex', help='rebuild the index and metadata.yaml of a bag whose '
                                        'recorder was killed',
                        description='Rewrite each MCAP file that lacks its summary (its '
                                    'writer did not finish it) with every message that can '
                                    'be read, and write metadata.yaml. The old file is '
                                    'kept as <file>.orig.')
    r.add_argument('bag', metavar='BAG', help='bag directory')
    r.add_argument('--force', action='store_true',
                   help='rewrite complete files and metadata.yaml too')
    r.add_argument('--no-backup', action='store_true',
                   help='do not keep the old files as <file>.orig')
    r.set_defaults(func=run_reindex)


# --- auv analyze ----------------------------------------------------------------------------
def _g(value: Optional[float]) -> str:
    return 'n/a' if value is None or not math.isfinite(value) else f'{value:.4g}'


def report_lines(analysis: Any) -> List[str]:
    """Return a :class:`~auv_control.analysis.bag_metrics.BagAnalysis` as printable lines."""
    from ..analysis.run_data import RUN_KEYS

    m = analysis.metrics
    run = ', '.join(f'{k} {m.run[k]}' for k in RUN_KEYS[:5] if m.run.get(k))
    out = [f'bag: {analysis.path}' + (f'  ({run})' if run else '')]
    out += [f'note: {n}' for n in m.notes]
    out.append(f'{m.ticks} ticks at {1.0 / m.period_s:.3f} Hz over {m.span_s:.3f} s '
               f'({m.missing_ticks} missing); window t = {m.window_s[0]:.2f} .. '
               f'{m.window_s[1]:.2f} s')
    headers = ['axis', 'unit', 'samples', 'RMSE', 'mean', 'max |e|', 'final', 'IAE']
    for title, rows in (('tracking (truth - reference, matched by stamp)', m.tracking),
                        ('estimation (estimate - truth, matched by stamp)', m.estimation)):
        if rows:
            out += ['', title, table(headers, [
                [a.axis, a.unit, a.samples, _g(a.rmse), _g(a.mean), _g(a.max_abs),
                 _g(a.final), _g(a.iae)] for a in rows], 'llrrrrrr')]
    if m.effort:
        out += ['', 'command (L2 = sum of u^2 T, in unit^2 s)', table(
            ['channel', 'unit', 'samples', 'RMS', 'max |u|', 'limit', 'L2', 'variation /s'],
            [[e.channel, e.unit, e.samples, _g(e.rms), _g(e.max_abs),
              '' if e.limit is None else _g(e.limit), _g(e.l2), _g(e.variation_per_s)]
             for e in m.effort], 'llrrrrrr')]
        out.append('saturation: ' + (
            f'{100 * m.saturation_fraction:.1f} % of the commands have a channel at the '
            "plant's actuator limit" if math.isfinite(m.saturation_fraction) else
            'n/a (no actuator limits known for this model)'))
    if m.observer:
        out += ['', 'observer: ' + ', '.join(f'{k} {_g(v)}' for k, v in m.observer.items())]
    if m.timing:
        out += ['', 'timing over the whole bag, ms (age = log time - stamp; after truth = '
                    'log time - log time of the true state of that stamp)', table(
                        ['topic', 'msgs', 'missing', 'dup', 'max gap', 'age p50', 'age max',
                         'after truth p50', 'p95', 'max'],
                        [[t.topic, t.messages, t.missing, t.duplicates, _g(t.max_gap_ms),
                          _g(t.age_p50_ms), _g(t.age_max_ms), _g(t.delay_p50_ms),
                          _g(t.delay_p95_ms), _g(t.delay_max_ms)] for t in m.timing],
                        'lrrrrrrrrr')]
    if m.events:
        out += ['', 'events', table(['t s', 'source', 'message'],
                                    [[f'{e.t_s:.3f}', e.source, e.message]
                                     for e in m.events], 'rll')]
    if m.statuses:
        out += ['', 'diagnostics', table(
            ['status', 'reports', 'worst', 'last message'],
            [[s.name, s.reports, _LEVELS.get(s.worst_level, str(s.worst_level)),
              s.last_message] for s in m.statuses], 'lrll')]
    return out


def comparison_table(analyses: Sequence[Any]) -> str:
    """Return one row per bag: run, window, RMSE per tracked axis, effort, timing."""
    axes: List[str] = []
    for a in analyses:
        axes += [f'{x.axis} {x.unit}' for x in a.metrics.tracking
                 if f'{x.axis} {x.unit}' not in axes]
    rows = []
    for a in analyses:
        m = a.metrics
        flat = m.flat()
        rmse = {f'{x.axis} {x.unit}': x.rmse for x in m.tracking}
        est = m.axis('depth', estimation=True)
        rows.append([Path(a.path).name, m.run.get('mode', '?'), m.run.get('model', '?'),
                     m.run.get('controller', '?'), m.run.get('seed', '?'),
                     f'{m.window_s[0]:.1f}-{m.window_s[1]:.1f}']
                    + [_g(rmse.get(x)) for x in axes]
                    + [_g(est.rmse if est else None), _g(100 * m.saturation_fraction),
                       int(flat['timing.missing_ticks'] + flat['timing.unanswered']),
                       _g(flat['timing.delay_max_ms'])])
    return table(['bag', 'mode', 'model', 'controller', 'seed', 'window s']
                 + [f'RMSE {x}' for x in axes]
                 + ['est. RMSE depth m', 'saturated %', 'missing', 'max delay ms'],
                 rows, 'llllrr' + 'r' * (len(axes) + 4))


def plot_reports(analyses: Sequence[Any], path: Path) -> Path:
    """
    Write one PNG panel per tracked axis and command channel; several bags are overlaid.

    Raises
    ------
    CliError
        Without matplotlib, or if the file cannot be written.

    """
    try:
        import matplotlib
        matplotlib.use('Agg')
        import matplotlib.pyplot as plt
    except ImportError:
        raise CliError('--plot needs matplotlib (pip install matplotlib)') from None
    reports = [a.metrics for a in analyses]
    panels: List[str] = []
    for r in reports:
        panels += [p for p in r.series if p not in panels]
    if not panels:
        raise CliError('nothing to plot: no tracked axis or command in the window')
    fig, axes = plt.subplots(len(panels), 1, figsize=(9, 2.2 * len(panels)), sharex=True,
                             squeeze=False)
    for ax, panel in zip(axes[:, 0], panels):
        for i, r in enumerate(reports):
            data = r.series.get(panel)
            if data is None:
                continue
            name = Path(analyses[i].path).name if len(reports) > 1 else ''
            color = f'C{i}'
            if 'command' in data:
                ax.plot(data['t_s'], data['command'], color=color, lw=1, label=name or None)
                continue
            ax.plot(data['t_s'], data['truth'], color=color, lw=1.2,
                    label=f'{name} truth'.strip())
            if 'estimate' in data and len(reports) == 1:
                ax.plot(data['t_estimate_s'], data['estimate'], color='C1', lw=0.8,
                        label='estimate')
            if i == 0:
                ax.plot(data['t_s'], data['reference'], 'k--', lw=0.9, label='reference')
        ax.set_ylabel(panel)
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7, loc='best')
    axes[-1, 0].set_xlabel('t [s]')
    fig.tight_layout()
    try:
        fig.savefig(path, dpi=110)
    except OSError as exc:
        raise CliError(f'cannot write {path}: {exc.strerror or exc}') from None
    finally:
        plt.close(fig)
    return path


def _write_json(target: str, data: Any) -> None:
    text = json.dumps(data, indent=1, allow_nan=False)
    if target == '-':
        print(text)
        return
    try:
        Path(target).write_text(text + '\n', encoding='utf-8')
    except OSError as exc:
        raise CliError(f'cannot write {target}: {exc.strerror or exc}') from None


@guarded
def run_analyze(args: argparse.Namespace) -> int:
    """Run ``auv analyze``."""
    from ..analysis.bag_metrics import analyze_bag

    if args.start < 0 or (args.end is not None and args.end <= args.start):
        raise CliError(f'the window needs 0 <= --start < --end, got --start {args.start} '
                       f'--end {args.end}')
    reports = [analyze_bag(b, args.start, args.end) for b in args.bags]
    if args.json is not None:
        _write_json(args.json, [r.to_dict() for r in reports])
    if args.json != '-':
        if len(reports) == 1 or args.full:
            for r in reports:
                print('\n'.join(report_lines(r)))
                print()
        if len(reports) > 1:
            print(comparison_table(reports))
    if args.plot:
        plot_reports(reports, Path(args.plot))
        print(f'plot: {args.plot}', file=sys.stderr if args.json == '-' else sys.stdout)
    return 0


# --- auv bag info ---------------------------------------------------------------------------
def _time_text(ns: int) -> str:
    if ns >= 86400 * 10**9 * 365:  # an epoch stamp (wall clock): show the date
        return datetime.fromtimestamp(ns * 1e-9, timezone.utc).strftime(
            '%Y-%m-%d %H:%M:%S.%f UTC')
    return f'{ns * 1e-9:.6f} s'


def bag_info(path: str) -> Dict[str, Any]:
    """
    Return the listing of ``auv bag info`` as JSON-ready data.

    Keys: ``path``, ``complete``, ``problems`` (list of str), ``files``, ``messages``,
    ``start_ns``, ``end_ns``, ``run`` (custom data without the parameter YAML) and
    ``topics`` (name, type, messages, first/last log time ns, rate Hz from log times).
    """
    from ..bag.scan import scan_bag

    scan = scan_bag(path)
    problems: List[str] = []
    for f in scan.files:
        if not f.complete:
            problems.append(f'{f.path.name}: {f.stopped or "no footer"}'
                            + (f' ({f.lost_bytes} bytes after the last whole record)'
                               if f.lost_bytes else ''))
        agree = f.summary_counts_agree()
        if agree is False:
            problems.append(f'{f.path.name}: the summary statistics disagree with the '
                            'messages read')
        if f.orphans:
            problems.append(f'{f.path.name}: {f.orphans} messages of undefined channels')
    topics = scan.topics()
    meta = scan.metadata_yaml
    if meta is None and Path(path).is_dir():
        problems.append('no metadata.yaml')
    elif meta is not None:
        listed = {t['topic_metadata']['name']: int(t.get('message_count', 0))
                  for t in meta.get('topics_with_message_count') or []}
        for name, (_, count, _, _) in topics.items():
            if name in listed and listed[name] != count:
                problems.append(f'metadata.yaml gives {listed[name]} messages on {name}, '
                                f'the files hold {count}')
        for name in set(listed) - set(topics):
            problems.append(f'metadata.yaml lists {name}, which no file holds')
    rows = []
    for name, (mtype, count, first, last) in topics.items():
        rate = ((count - 1) / ((last - first) * 1e-9)
                if count > 1 and last is not None and first is not None and last > first
                else None)
        rows.append({'topic': name, 'type': mtype, 'messages': count, 'first_ns': first,
                     'last_ns': last, 'rate_hz': rate})
    firsts = [r['first_ns'] for r in rows if r['first_ns'] is not None]
    lasts = [r['last_ns'] for r in rows if r['last_ns'] is not None]
    run = {k: v for k, v in scan.custom_data().items()
           if k not in ('parameters', 'plant.parameters')}
    files = [{'name': f.path.name, 'bytes': f.size_bytes, 'chunks': f.chunks,
              'compression': f.compression, 'complete': f.complete,
              'library': f.header.library if f.header else '',
              'profile': f.header.profile if f.header else ''} for f in scan.files]
    return {'path': str(path), 'complete': scan.complete and not problems,
            'problems': problems, 'files': files, 'messages': scan.messages,
            'start_ns': min(firsts) if firsts else None,
            'end_ns': max(lasts) if lasts else None, 'run': run, 'topics': rows}


def info_lines(info: Dict[str, Any]) -> List[str]:
    """Return the listing of :func:`bag_info` as printable lines."""
    out = [f'bag: {info["path"]}']
    if info['complete']:
        out.append('state: complete (every file ends in its summary and footer; '
                   'metadata.yaml agrees)')
    else:
        out.append('state: INCOMPLETE or inconsistent: ' + '; '.join(info['problems']))
        bag = Path(info['path'])
        out.append(f'       auv bag reindex {bag if bag.is_dir() else bag.parent} rebuilds '
                   'the summaries and metadata.yaml')
    for f in info['files']:
        out.append(f'file: {f["name"]}  {f["bytes"] / 1024:.1f} KiB, chunks: {f["chunks"]}'
                   f' ({f["compression"] or "uncompressed"}), library {f["library"] or "?"},'
                   f' profile {f["profile"] or "?"}')
    start, end = info['start_ns'], info['end_ns']
    if start is not None:
        out.append(f'span: {(end - start) * 1e-9:.3f} s of log time from '
                   f'{_time_text(start)}; {info["messages"]} messages on '
                   f'{sum(1 for t in info["topics"] if t["messages"])} topics')
    else:
        out.append('span: no message')
    if info['run']:
        out.append('run: ' + ', '.join(f'{k} {v}' for k, v in info['run'].items()))
    rows = [[t['topic'], t['type'], t['messages'],
             '' if t['rate_hz'] is None else f'{t["rate_hz"]:.3f}',
             '' if t['first_ns'] is None else f'{(t["first_ns"] - start) * 1e-9:.3f}',
             '' if t['last_ns'] is None else f'{(t["last_ns"] - start) * 1e-9:.3f}']
            for t in info['topics']]
    out += ['', table(['topic', 'type', 'messages', 'rate Hz', 'first s', 'last s'], rows,
                      'llrrrr')]
    return out


@guarded
def run_info(args: argparse.Namespace) -> int:
    """Run ``auv bag info``."""
    info = bag_info(args.bag)
    if args.json is not None:
        _write_json(args.json, info)
    if args.json != '-':
        print('\n'.join(info_lines(info)))
    return 1 if args.check and not info['complete'] else 0


# --- auv bag reindex ------------------------------------------------------------------------
@guarded
def run_reindex(args: argparse.Namespace) -> int:
    """Run ``auv bag reindex``."""
    from ..bag.reindex import reindex

    result = reindex(args.bag, force=args.force, keep_original=not args.no_backup)
    for f in result.files:
        if f.rewritten:
            line = (f'{f.name}: rewritten with a summary, {f.messages} messages'
                    + (f' (read until: {f.stopped}' + (f'; {f.lost_bytes} bytes dropped'
                                                       if f.lost_bytes else '') + ')'
                       if f.stopped else ''))
            if f.backup:
                line += f'; old file kept as {Path(f.backup).name}'
        else:
            line = f'{f.name}: complete, {f.messages} messages, left as is'
        print(line)
    if result.metadata_written:
        print('metadata.yaml written' + (f' (run metadata from {result.custom_data_source})'
                                         if result.custom_data_source else
                                         ' (no run metadata found)'))
    elif not result.changed:
        print('nothing to do: every file is complete and metadata.yaml exists '
              '(--force rewrites them)')
    return 0
