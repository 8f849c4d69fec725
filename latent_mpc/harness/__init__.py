"""The experiment harness: run directories, logs, rollout, train, evaluate, compare, render.

Composes ``sim``, ``control`` and ``learning``; nothing below it imports from here.
"""
