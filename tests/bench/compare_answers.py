#!/usr/bin/env python3
"""Compares two answer_dump outputs: statuses, counts, and how far the
OPTIMAL forces and costs moved (relative to the largest force / the cost).

    compare_answers.py before.txt after.txt
"""
import sys


def load(path):
    lines = open(path).read().split('\n')
    answers = []
    for i in range(0, len(lines) - 1, 2):
        values = lines[i].split()
        meta = lines[i + 1].split()
        c = values.index('C')
        answers.append((meta, [float(v) for v in values[1:c]], float(values[c + 1])))
    return answers


def main():
    a, b = load(sys.argv[1]), load(sys.argv[2])
    if len(a) != len(b):
        sys.exit(f'{len(a)} against {len(b)} solves')
    status = counts = 0
    forces, costs = [], []
    for (ma, fa, ca), (mb, fb, cb) in zip(a, b):
        status += ma[1] != mb[1]
        if ma[2:4] != mb[2:4]:
            counts += 1
            print('counts differ:', ' '.join(ma[:4]), '->', ' '.join(mb[1:4]))
        if ma[1] != 'OPTIMAL' or mb[1] != 'OPTIMAL' or len(fa) != len(fb) or not fa:
            continue
        scale = max(abs(v) for v in fa)
        forces.append(max(abs(x - y) for x, y in zip(fa, fb)) / scale)
        if ca:
            costs.append(abs(ca - cb) / abs(ca))
    forces.sort()
    print(f'{len(a)} solves: status differs in {status}, iteration counts in {counts}; '
          f'OPTIMAL forces moved by a median {forces[len(forces) // 2]:.1e} and at most '
          f'{forces[-1]:.1e} of the largest force; costs by at most {max(costs):.1e}')


if __name__ == '__main__':
    main()
