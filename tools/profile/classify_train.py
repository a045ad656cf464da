#!/usr/bin/env python3
"""Classify call-graph samples of an otter_train run (stacks.py pickle): phase x leaf kind."""
import collections, pickle, re, sys
S = pickle.load(open(sys.argv[1], 'rb'))
OPS = re.compile(r'at::_ops::(\w+)::|generated::(\w+)::apply|at::native::(?:\(anonymous namespace\)::)?(\w+)|torch::autograd::(\w+Backward\w*)')
def has(st, s): return any(s in f for f, _ in st)
def phase(st):
    if has(st, 'DockingEnv::step'): return 'rollout: env step'
    if has(st, 'compute_gae'): return 'gae'
    if has(st, 'Engine::') or has(st, 'Backward') or has(st, 'FastTanhFn>::apply'): return 'update: backward'
    if has(st, 'PPOUpdater::update'):
        if has(st, 'Adam::step'): return 'update: Adam step'
        if has(st, 'clip_grad_norm'): return 'update: clip_grad_norm'
        return 'update: forward + loss'
    if has(st, 'Trainer::rollout'):
        if has(st, 'for_each_worker') or has(st, 'action_mean') or has(st, 'ActorCriticImpl::value'): return 'rollout: policy/value inference'
        if has(st, 'RunningMeanStd') or has(st, 'ObsNorm') or has(st, 'normalize') or has(st, 'RewardScal') or has(st, 'Running'): return 'rollout: normaliser/reward scaling'
        return 'rollout: other'
    if has(st, 'Trainer::iterate'): return 'iterate: other (noise normal_, ...)'
    if has(st, 'WorkerPool::loop'): return 'worker pool thread'
    if has(st, 'Trainer::Trainer') or has(st, '_dl_') or has(st, 'DockingEnv::DockingEnv') or has(st, 'load_task_config'): return 'startup'
    if has(st, 'checkpoint') or has(st, 'save_tensors') or has(st, 'state_dict'): return 'checkpoint'
    return 'unattributed (truncated stack)'
def op(st):
    for f, d in st:
        m = OPS.search(f)
        if m: return next(g for g in m.groups() if g)
    return '?'
def kind(st):
    f, d = st[0]
    if d.startswith('[kernel'): return 'kernel'
    if d.startswith('libopenblas'):
        if 'sgemm_kernel' in f: return 'OpenBLAS ' + f
        if 'copy' in f: return 'OpenBLAS pack (%s)' % f
        return 'OpenBLAS other (%s)' % f
    if d.startswith('libc.so'):
        if re.search(r'mem(move|cpy|set)', f): return 'libc %s [%s]' % (re.search(r'mem(move|cpy|set)', f).group(0), op(st))
        if re.search(r'malloc|free|chunk|consolidate|calloc|memalign|sysmalloc|tcache', f): return 'malloc/free'
        if 'pthread' in f or 'sched_yield' in f or 'futex' in f: return 'libc threads (%s)' % f
        return 'libc other'
    if d == 'otter_train':
        if 'tanh' in f.lower() or 'FastTanh' in f or 'Eigen' in f: return 'fast tanh (Eigen, ours)'
        if 'otter::rl' in f and 'compute_gae' in f: return 'GAE loop (ours)'
        if re.search(r'otter::(DockingEnv|\(anonymous namespace\)::(observe|step_block|store)|step_blocks|BatchState)', f): return 'env (otter_core)'
        if 'WorkerPool' in f or 'spin_until' in f: return 'worker pool spin'
        return 'otter_train other (%s)' % f[:60]
    if d.startswith('libtorch_cpu'):
        if f.startswith('[') or f.startswith('0x') or 'serial_for_each' in f or 'cpu_kernel' in f or 'vectorized_loop' in f:
            return 'ATen kernel [%s]' % op(st)
        return 'ATen/autograd framework (%s)' % f[:60]
    if d.startswith('libc10') or d.startswith('libstdc++') or d.startswith('libtorch.so'): return 'c10/libstdc++/libtorch framework'
    if d.startswith('libsleef'): return 'ATen kernel [sleef %s]' % op(st)
    if d.startswith('ld-linux'): return 'ld.so (%s)' % f[:30]
    if d.startswith('libgomp'): return 'libgomp'
    return 'other ' + d
by_kind, by_phase, cross = collections.Counter(), collections.Counter(), collections.Counter()
tot = 0
for tid, st in S:
    if not st: continue
    tot += 1; k, p = kind(st), phase(st)
    by_kind[k] += 1; by_phase[p] += 1; cross[(p, k)] += 1
def show(c, n=40):
    for k, v in c.most_common(n): print('%6.2f%%  %6d  %s' % (100 * v / tot, v, k))
print('total samples', tot); print('== by phase'); show(by_phase)
print('== by leaf'); show(by_kind, 60)
print('== phase x leaf (top)')
for (p, k), v in cross.most_common(45): print('%6.2f%%  %-40s %s' % (100 * v / tot, p, k))
# coarse groups
def group(k):
    if k.startswith('OpenBLAS sgemm_kernel'): return 'OpenBLAS sgemm kernel'
    if k.startswith('OpenBLAS'): return 'OpenBLAS packing/other'
    if k.startswith('ATen kernel'): return 'ATen kernels (elementwise, reductions, index_select, randperm...)'
    if k.startswith('fast tanh'): return 'fast tanh (Eigen)'
    if k.startswith('libc mem'): return 'memcpy/memmove/memset'
    if k == 'malloc/free': return 'malloc/free'
    if k.startswith('ATen/autograd framework') or k.startswith('c10/') : return 'dispatch/autograd/TensorImpl overhead'
    if k.startswith('env'): return 'env (otter_core)'
    if k == 'kernel': return 'kernel'
    return 'other (' + k.split(' (')[0] + ')'
g = collections.Counter()
for k, v in by_kind.items(): g[group(k)] += v
print('== groups'); show(g)

# ---- final table: phase x group
def group2(st):
    f, d = st[0]; names = [x for x, _ in st if not x.startswith('[')]
    if d.startswith('libopenblas') or (d.startswith('libc') and any('sgemm' in x for x in names[:3])):
        return 'OpenBLAS sgemm kernel' if 'sgemm_kernel' in f else 'OpenBLAS packing + beta'
    if d == 'otter_train' and ('FastTanh' in f or 'fast_tanh' in f): return 'fast tanh (ours)'
    if any('index_select' in x for x in names[:4]): return 'ATen gather (index_select)'
    if any('structured_addmm_out_cpu' in x for x in names[:6]) and any('copy_' in x for x in names[:4]): return 'ATen addmm bias broadcast copy'
    if d.startswith('libtorch_cpu') and (f.startswith('[') or 'serial_for_each' in f) and any('serial_for_each' in x or 'reduce' in x or 'sum_out' in x for x in names[:5]):
        return 'ATen elementwise/reduction kernels'
    if d.startswith('libsleef'): return 'ATen elementwise/reduction kernels'
    if d == 'otter_train' and re.search(r'otter::(DockingEnv|\(anonymous namespace\)::(observe|step_block|store)|step_blocks|BatchState)', f): return 'env (otter_core)'
    if d.startswith('[kernel'): return 'kernel'
    if d.startswith('ld-linux'): return 'ld.so'
    if d.startswith('libc') and re.search(r'malloc|free|chunk|consolidate|tcache', f): return 'framework: malloc/free'
    return 'framework: dispatch/autograd/TensorImpl/other'
cross2, ph, gr = collections.Counter(), collections.Counter(), collections.Counter()
for tid, st in S:
    if not st: continue
    p, g2 = phase(st), group2(st)
    cross2[(p, g2)] += 1; ph[p] += 1; gr[g2] += 1
print('== final groups'); show(gr)
print('== phase x group')
for p, _ in ph.most_common():
    print('%6.2f%%  %s' % (100 * ph[p] / tot, p))
    for (pp, g2), v in sorted(cross2.items(), key=lambda kv: -kv[1]):
        if pp == p and v / tot >= 0.002: print('          %6.2f%%  %s' % (100 * v / tot, g2))
