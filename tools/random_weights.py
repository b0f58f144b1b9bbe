#!/usr/bin/env python3
"""A safetensors file of random f32 weights under a publisher's key names and shapes, for timing
runs where no pretrained file exists (never for results): the names and shapes are those the
backbone fixture records (metadata `weights.<case>` of crates/vision/tests/fixtures/
backbones.safetensors: resnet18, edgenext, dinov2-hf, dinov2-hub, openclip, siglip, ...).
Standard library only.

    python3 tools/random_weights.py crates/vision/tests/fixtures/backbones.safetensors edgenext out.safetensors
"""
import json, struct, sys, random, array
fixture, case, out = sys.argv[1:4]
f = open(fixture, 'rb'); n = struct.unpack('<Q', f.read(8))[0]; h = json.loads(f.read(n))
shapes = json.loads(h['__metadata__'][f'weights.{case}'])
header, offset, blobs = {}, 0, []
rng = random.Random(0)
for k, shape in shapes.items():
    count = 1
    for d in shape: count *= d
    if k.endswith('running_var'):
        vals = array.array('f', [1.0] * count)
    else:
        vals = array.array('f', [rng.uniform(-0.05, 0.05) for _ in range(count)])
    b = vals.tobytes(); blobs.append(b)
    header[k] = {'dtype': 'F32', 'shape': shape, 'data_offsets': [offset, offset + len(b)]}
    offset += len(b)
hb = json.dumps(header).encode(); hb += b' ' * ((8 - len(hb) % 8) % 8)
with open(out, 'wb') as o:
    o.write(struct.pack('<Q', len(hb))); o.write(hb)
    for b in blobs: o.write(b)
print(out, len(shapes), 'tensors', offset, 'bytes')
