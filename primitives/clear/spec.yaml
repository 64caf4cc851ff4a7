# An analytic relation (cpmlang/compose/analytic.py): no weights, an energy added as guidance.
name: clear
kind: analytic
description: Every point of the part of F stays at least the margin away from the other part, along the path by default.
signature: [function, static]   # clear(<part of F>, <part of A or of another role>)
energy: cpmlang.compose.energies:clear
options: {margin: 0.01}         # m
phases: [path, start, end, middle]    # the first is the default
