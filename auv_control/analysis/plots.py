"""
PNG figures of analyzed runs (``auv analyze --plot DIR``; matplotlib, Agg, imported lazily).

Per bag, into ``DIR`` (``<name>`` is the bag directory's name, made unique):

- ``<name>_tracking.png``: reference, truth and estimate per tracked axis;
- ``<name>_error.png``: tracking error (truth - reference) and estimation error
  (estimate - truth) per axis, with the settling band and the settling time;
- ``<name>_commands.png``: every command channel, with its actuator limit;
- ``<name>_observer_gain.png``: the observer gain in use (1/s), the dynamic gain B and
  the output innovation (m), when the bag has them.

Every panel marks the events of the window (``/auv/events``): controller switches in
red, scenario changes in blue, other events in grey, labelled on the top panel. With
several bags, ``comparison_error.png`` overlays their tracking errors.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Dict, List, Sequence

#: Event sources and their colour on the plots.
EVENT_COLOURS: Dict[str, str] = {'controller: switch': 'tab:red', 'plant: scenario': 'tab:blue'}


def _pyplot() -> Any:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def _names(analyses: Sequence[Any]) -> List[str]:
    out: List[str] = []
    for a in analyses:
        base = Path(a.path).name or 'bag'
        if base.endswith('.mcap'):
            base = base[:-5]
        name, i = base, 2
        while name in out:
            name, i = f'{base}_{i}', i + 1
        out.append(name)
    return out


def _mark_events(axes: Sequence[Any], metrics: Any) -> None:
    lo, hi = metrics.window_s
    shown = [e for e in metrics.events if lo <= e.t_s <= hi]
    for k, ax in enumerate(axes):
        for e in shown:
            colour = EVENT_COLOURS.get(e.source, '0.5')
            ax.axvline(e.t_s, color=colour, lw=0.9, ls='--', alpha=0.8)
            if k == 0:
                ax.annotate(e.message, (e.t_s, 1.0), xycoords=('data', 'axes fraction'),
                            xytext=(2, -2), textcoords='offset points', fontsize=6,
                            color=colour, rotation=90, va='top', ha='left')


def _figure(plt: Any, panels: int, title: str) -> Any:
    fig, axes = plt.subplots(panels, 1, figsize=(9, 1.2 + 2.0 * panels), sharex=True,
                             squeeze=False)
    fig.suptitle(title, fontsize=9)
    return fig, list(axes[:, 0])


def _save(plt: Any, fig: Any, axes: Sequence[Any], path: Path) -> Path:
    for ax in axes:
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7, loc='best')
    axes[-1].set_xlabel('t [s] (from the first true-state stamp)')
    fig.tight_layout()
    try:
        fig.savefig(path, dpi=100)
    finally:
        plt.close(fig)
    return path


def plot_run(analysis: Any, directory: Path, name: str) -> List[Path]:
    """Write the figures of one :class:`~auv_control.analysis.bag_metrics.BagAnalysis`."""
    plt = _pyplot()
    m = analysis.metrics
    title = f'{analysis.path}: ' + ', '.join(f'{k} {m.run[k]}' for k in (
        'model', 'controller', 'observer', 'seed') if m.run.get(k))
    tracking = m.series.get('tracking', {})
    commands = m.series.get('commands', {})
    gain = m.series.get('gain')
    written: List[Path] = []
    if tracking:
        fig, axes = _figure(plt, len(tracking), title)
        for ax, (axis, s) in zip(axes, tracking.items()):
            if 'estimate' in s:
                ax.plot(s['t_estimate_s'], s['estimate'], color='C1', lw=0.8,
                        label='estimate')
            ax.plot(s['t_s'], s['truth'], color='C0', lw=1.2, label='truth')
            ax.plot(s['t_s'], s['reference'], 'k--', lw=0.9, label='reference')
            ax.set_ylabel(f'{axis} [{s["unit"]}]')
        _mark_events(axes, m)
        written.append(_save(plt, fig, axes, directory / f'{name}_tracking.png'))

        fig, axes = _figure(plt, len(tracking), title)
        for ax, (axis, s) in zip(axes, tracking.items()):
            if 'estimate_error' in s:
                ax.plot(s['t_estimate_s'], s['estimate_error'], color='C1', lw=0.7,
                        alpha=0.7, label='estimate - truth')
            ax.plot(s['t_s'], s['error'], color='C0', lw=1.0, label='truth - reference')
            stat = m.axis(axis)
            if stat is not None and stat.band == stat.band:  # a finite band
                for sign in (1, -1):
                    ax.axhline(sign * stat.band, color='0.4', lw=0.7, ls=':',
                               label='settling band' if sign > 0 else None)
                if stat.settling_s == stat.settling_s:
                    ax.axvline(m.window_s[0] + stat.settling_s, color='C2', lw=0.9,
                               label=f'settled {stat.settling_s:.2f} s')
            ax.set_ylabel(f'{axis} error [{s["unit"]}]')
        _mark_events(axes, m)
        written.append(_save(plt, fig, axes, directory / f'{name}_error.png'))
    if commands:
        fig, axes = _figure(plt, len(commands), title)
        for ax, (channel, s) in zip(axes, commands.items()):
            ax.plot(s['t_s'], s['command'], color='C3', lw=0.9, label=channel)
            if s['limit'] is not None:
                for sign in (1, -1):
                    ax.axhline(sign * s['limit'], color='k', lw=0.7, ls=':',
                               label='actuator limit' if sign > 0 else None)
            ax.set_ylabel(f'{channel} [{s["unit"]}]')
        _mark_events(axes, m)
        written.append(_save(plt, fig, axes, directory / f'{name}_commands.png'))
    if gain is not None:
        fig, axes = _figure(plt, 3, title)
        for ax, key, label in zip(axes, ('gain', 'B', 'innovation'),
                                  ('gain in use [1/s]', 'dynamic gain B [-]',
                                   'innovation [m]')):
            ax.plot(gain['t_s'], gain[key], color='C4', lw=1.0)
            ax.set_ylabel(label)
        _mark_events(axes, m)
        written.append(_save(plt, fig, axes, directory / f'{name}_observer_gain.png'))
    return written


def plot_comparison(analyses: Sequence[Any], directory: Path, names: Sequence[str]) -> Path:
    """Write ``comparison_error.png``: the tracking errors of several runs overlaid."""
    plt = _pyplot()
    axes_names: List[str] = []
    for a in analyses:
        axes_names += [k for k in a.metrics.series.get('tracking', {}) if k not in axes_names]
    fig, axes = _figure(plt, max(1, len(axes_names)), 'tracking error (truth - reference)')
    for ax, axis in zip(axes, axes_names):
        for i, (a, name) in enumerate(zip(analyses, names)):
            s = a.metrics.series.get('tracking', {}).get(axis)
            if s is not None:
                ax.plot(s['t_s'], s['error'], color=f'C{i % 10}', lw=0.9, label=name)
                unit = s['unit']
        ax.set_ylabel(f'{axis} error [{unit}]')
    return _save(plt, fig, axes, directory / 'comparison_error.png')


def write_plots(analyses: Sequence[Any], directory: str | Path) -> List[Path]:
    """
    Write the figures of every analysis into ``directory`` (created if needed).

    Raises
    ------
    ImportError
        Without matplotlib.
    OSError
        If the directory or a file cannot be written.

    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    names = _names(analyses)
    written: List[Path] = []
    for a, name in zip(analyses, names):
        written += plot_run(a, directory, name)
    if len(analyses) > 1:
        written.append(plot_comparison(analyses, directory, names))
    return written
