#!/usr/bin/env python3
"""Writes a reg checkpoint whose actor is the JAX learner's (an actor_STEP.npz from
train.py): copies TEMPLATE, a reg IQL checkpoint of the same env (its metadata and other
networks are kept; only the policy is read by reg-eval), and overwrites its actor.*
tensors in place. Flax Dense kernels are in x out; reg stores out x in.

    python to_reg.py TEMPLATE.safetensors actor_STEP.npz OUT.safetensors
    reg-eval --env hopper-medium-v2 --ckpt OUT.safetensors
"""
import sys, json, struct
import numpy as np
template, npz, out = sys.argv[1:4]
p = np.load(npz)
new = {
    'actor.l0.weight': p['MLP_0/Dense_0/kernel'].T, 'actor.l0.bias': p['MLP_0/Dense_0/bias'],
    'actor.l1.weight': p['MLP_0/Dense_1/kernel'].T, 'actor.l1.bias': p['MLP_0/Dense_1/bias'],
    'actor.l2.weight': p['Dense_0/kernel'].T, 'actor.l2.bias': p['Dense_0/bias'],
    'actor.log_std': np.clip(p['log_stds'], -5.0, 2.0),
}
raw = bytearray(open(template, 'rb').read())
n = struct.unpack('<Q', raw[:8])[0]
h = json.loads(raw[8:8 + n])
for k, v in new.items():
    a, b = h[k]['data_offsets']
    assert h[k]['dtype'] == 'F32' and list(v.shape) == h[k]['shape'], k
    raw[8 + n + a:8 + n + b] = np.ascontiguousarray(v, dtype='<f4').tobytes()
open(out, 'wb').write(raw)
print(out)
