"""Development tools that run from a checkout and are not part of the product.

Nothing here is in the wheel (pyproject's packages.find includes only the product packages), and
no product package imports it; tests and benches run from a checkout may.

    rover_emulator   a rosbridge v2 stand-in for the real Archimede, with fault injection
"""
