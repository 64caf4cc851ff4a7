# An analytic relation (cpmlang/compose/analytic.py): no weights, an energy added as guidance.
name: above
kind: analytic
description: The lowest point of the part of F is at least the given height above the highest point of the other part, at the start by default.
signature: [function, static]   # above(<part of F>, <part of A or of another role>)
energy: cpmlang.compose.energies:above
options: {by: 0.0}              # m
phases: [start, end, path, middle]
