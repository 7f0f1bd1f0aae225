"""Matplotlib figures of sweep results (Agg backend, no display needed)."""
from __future__ import annotations

from ..sweep.summary import branch


def plot_odte(rows, summary, path, title='ODTE against mesh frequency', ax=None, label=''):
    """Up and down branches of ODTE against mesh frequency, jumps marked; saves ``path``."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    own = ax is None
    if own:
        fig, ax = plt.subplots(figsize=(8, 4.5), dpi=120)
    styles = {'up': dict(ls='-', marker='.', color='tab:blue'),
              'down': dict(ls='--', marker='.', color='tab:orange')}
    for d in ('up', 'down'):
        f, v = branch(rows, d)
        if len(f):
            ax.plot(f, v * 1e6, label=f'{label}{d} sweep', ms=3, lw=1, **styles[d])
    for d, jumps in (summary or {}).get('jumps', {}).items():
        for j in jumps:
            ax.annotate('', xy=(j['to_hz'], j['odte_after_m'] * 1e6),
                        xytext=(j['from_hz'], j['odte_before_m'] * 1e6),
                        arrowprops=dict(arrowstyle='->', color=styles[d]['color'], lw=1.5))
    bands = (summary or {}).get('multivalued_bands_hz') or []
    for i, (lo, hi) in enumerate(bands):
        ax.axvspan(lo, hi, color='0.9', zorder=0, label='up and down differ' if i == 0 else None)
    ax.set_xlabel('mesh frequency [Hz]')
    ax.set_ylabel('ODTE [µm]')
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(loc='best', fontsize=8)
    if own:
        fig.tight_layout()
        fig.savefig(path)
        plt.close(fig)
    return path
