"""Networks, one folder per method family (``psv``, ``sne``, ``off``: a DVC stage of one method depends on its
own folder only) and the pretrained-weight checks they share (:mod:`.weights`)."""
