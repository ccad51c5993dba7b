"""Linux implementations of the hal interfaces, for ``hil-run --backend linux``.

==================  ======================================================================
module              what
==================  ======================================================================
``i2c``             ``LinuxI2cBus``: i2c-dev ``I2C_RDWR`` (SMBus fallback), errno -> hal errors
``spi``             ``LinuxSpiDevice``: spidev ``xfer2`` (board extra ``spidev``)
``can``             ``LinuxCanBus``: python-can SocketCAN, bus-off + ``CanRestartPolicy``
``gpio``            ``GpiodLineGroup`` / ``LinuxGpioLine``: libgpiod v2 (board extra ``gpiod``)
``adc``             ``IioAdcChannel``: IIO sysfs ``in_voltageN_raw`` / ``_scale``
``serial``          ``LinuxSerialPort``: pyserial, non-blocking reads, ``request``
``clock``           ``MonotonicClock``: CLOCK_MONOTONIC, absolute deadlines, overruns
``watchdog``        ``SystemdNotifier``: sd_notify READY / WATCHDOG / STATUS
``build``           ``LinuxHandles``: opens and shares the handles a board file names
==================  ======================================================================

Nothing here imports drivers, firmware, the sim backend or the board loader; the board
builder that joins handles, drivers and nodes is ``boards/linux_build.py``.
"""
