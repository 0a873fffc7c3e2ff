"""Control: the study's strategies S1-S4 and their gains (:mod:`.controllers`), the field's
top-drive controllers' tuning rules (:mod:`.field`) and the bit-speed observer's design
(:mod:`.observer`); their compiled parts are in :mod:`stickslip.parts`. docs/model.md §7,
§14."""
