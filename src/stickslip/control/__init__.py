"""Control: the strategies S1-S4 and their PD laws (:mod:`.controllers`), the field's
top-drive controllers and their tuning rules (:mod:`.field`), the bit-speed observer
(:mod:`.observer`), their compiled engine parts (:mod:`.parts`) and the linear analysis of
the field controllers (:mod:`.field_linear`). docs/model.md §7, §14."""
