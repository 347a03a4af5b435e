#!/usr/bin/env python3
"""The longest Rust functions under src/, in lines from `fn` to its closing brace.

Usage: scripts/function-lengths.py [COUNT]  (default 10); exits 1 where one exceeds 150 lines.
"""
import os
import re
import sys

LIMIT = 150
START = re.compile(r'^(\s*)(pub(\([^)]*\))? )?(const )?(async )?(unsafe )?fn (\w+)')

lengths = []
for root, _, files in os.walk('src'):
    for name in files:
        if not name.endswith('.rs'):
            continue
        path = os.path.join(root, name)
        lines = open(path, encoding='utf-8').read().split('\n')
        for i, line in enumerate(lines):
            m = START.match(line)
            if not m or line.rstrip().endswith(';'):
                continue
            indent = m.group(1)
            end = next((j for j in range(i, len(lines)) if lines[j] == indent + '}'), i)
            lengths.append((end - i + 1, path, i + 1, m.group(7)))
lengths.sort(reverse=True)
for n, path, line, fn in lengths[: int(sys.argv[1]) if len(sys.argv) > 1 else 10]:
    print(f'{n:5} {path}:{line} {fn}')
sys.exit(1 if lengths and lengths[0][0] > LIMIT else 0)
