"""The injector's elements, each an effect with its paper variant and its extensions: the
paper's equations (``physics``), magnetic circuit, contacts, seat force, coil, electrical
state, gas flow, drive circuits and faults."""
