"""sosrl: self-organizing multi-agent systems trained by independent deep Q-learning on TorchRL.

A reproduction of Ji & Jin (2021), AI EDAM 35:404–422, and a toolkit beyond it.
"""

__version__ = "0.1.0"
