# An analytic relation (cpmlang/compose/analytic.py): no weights, an energy added as guidance.
name: upright
kind: analytic
description: F keeps its observed up direction (it may turn about the vertical), at the start by default.
signature: [function]           # upright(<part of F>)
energy: cpmlang.compose.energies:upright
phases: [start, end, path, middle]
