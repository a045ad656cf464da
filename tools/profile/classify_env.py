#!/usr/bin/env python3
"""Sum samples of ipchains.py output (env step) into the categories of docs/performance.md."""
import collections, json, sys
cat = collections.Counter(); total = 0
def outer_line(chain, fname='docking_env.cpp'):
    for f, fl, ln in reversed(chain):   # outermost frame in docking_env.cpp
        if fl == fname: return ln
    return None
for l in open(sys.argv[1]):
    r = json.loads(l); n = r['n']; total += n
    sym, ch, dso = r['sym'], r['chain'], r['dso']
    files = {c[1] for c in ch}; funcs = ' '.join(c[0] for c in ch)
    if dso != sys.argv[2]:
        k = 'other: ' + ('kernel' if 'kernel' in dso else dso)
        if 'memmove' in sym: k = 'bookkeeping: memmove (copy_n ret_ -> scratch, finish_block_scalar)'
        if dso.startswith('libm'): k = 'autoreset: libm (' + sym + ')'
    elif 'step_block' in sym and 'range' not in sym:
        k = 'dynamics (dynamics.cpp)'
    elif 'observe_lanes' in sym:
        if 'rng.hpp' in files:
            k = 'noise: Box-Muller log/sqrt/sincos' if 'normal2f_from_bits' in funcs else 'noise: RNG hash (mix64)'
        elif 'errors_f' in funcs: k = 'obs: errors_f (x_t, y_t, e_psi, e_d)'
        else:
            ln = outer_line(ch)
            k = 'obs: step_obs gather' if ln == 127 else 'obs: scale + SoA store, loads'
    elif 'write_rows' in sym: k = 'obs: write_rows (SoA -> row-major transpose)'
    elif 'observe_block' in sym: k = 'obs: observe_block (call setup)'
    elif 'step_blocks_range' in sym:
        ln = outer_line(ch)
        if ln is None: k = 'step_blocks_range: ?'
        elif 356 <= ln <= 391: k = 'actions: sanitise + map (sec. 1)'
        elif 392 <= ln <= 394: k = 'dynamics (dynamics.cpp)'
        elif ln == 433 or ln == 437: k = 'task: r_n table gather (rn_table[n])'
        elif 395 <= ln <= 468: k = 'task: errors, reward, outcome lanes (sec. 3)'
        elif 469 <= ln <= 475: k = 'obs: observe_block (call setup)'
        elif 476 <= ln <= 482: k = 'task: outcome/terminated/truncated byte stores'
        else: k = 'step_blocks_range: line %d' % ln
    elif any(s in sym for s in ('finish_block_scalar', 'begin_episode', 'set_vessel', 'set_current')):
        k = 'autoreset: ' + sym.split('DockingEnv')[-1][:25] if 'DockingEnv' in sym else 'autoreset: BatchState setters'
    elif 'step_blocks' in sym: k = 'dynamics (dynamics.cpp)'
    elif 'DockingEnv4step' in sym: k = 'bookkeeping: DockingEnv::step (finished_ list, counters)'
    else: k = 'other: ' + sym[:50]
    cat[k] += n
groups = collections.Counter()
for k, n in cat.most_common():
    print('%6.2f%%  %7d  %s' % (100 * n / total, n, k)); groups[k.split(':')[0].split(' (')[0]] += n
print('--- groups, total samples', total)
for k, n in groups.most_common(): print('%6.2f%%  %s' % (100 * n / total, k))
