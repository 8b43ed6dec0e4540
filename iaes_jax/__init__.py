"""iaes-jax: online, lifelong neuro-evolution (iAES, iAES-HoF, (1+1)-online EA) as batched JAX programs.

Importing the package is cheap and does not start jax; the submodules
(``iaes_jax.arena``, ``iaes_jax.rollout``, ...) do.
"""
__version__ = "0.1.0"
