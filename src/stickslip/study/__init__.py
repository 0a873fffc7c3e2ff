"""The study reproduced end to end (``stickslip reproduce``, :mod:`.reproduce`) and its
report: the document model rendered as Markdown and HTML (:mod:`.report`) and its words,
every number read from the run's data (:mod:`.narrative`)."""
