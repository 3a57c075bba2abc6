"""Stage 05_train: supervised (SL) and contrastive (CL) encoders of Pole-Images, plus baselines.

The encoder itself, its checkpoint format and its embeddings are spl/encoders/ (a library the
descriptors read too). `sampler.py` is the training set and its batches, `augment.py` the
sparsity augmentation, `losses.py` the losses as plain functions and `objectives/` the
objectives the loop calls with one signature (one class in one module each), `loop.py` the training loop, `split.py` the
train / validation / unseen split, `stage.py` the stage and `figures.py` its figures.
"""
