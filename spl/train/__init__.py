"""Stage 05_train: supervised (SL) and contrastive (CL) encoders of Pole-Images, plus baselines.

`model.py` is the encoder, `sampler.py` the training set and its batches, `augment.py` the
sparsity augmentation, `losses.py` the losses as plain functions and `objectives.py` the
objectives the loop calls with one signature, `loop.py` the training loop, `checkpoint.py`
the one checkpoint format, `embedding.py` embeddings and the `raw` baseline, `stage.py` the
stage and `figures.py` its figures.
"""
