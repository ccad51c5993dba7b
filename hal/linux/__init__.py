"""Linux implementations of the hal interfaces (smbus2, spidev, SocketCAN, gpiod, IIO,
pyserial, CLOCK_MONOTONIC). Lands with the Linux-backend issue; until then
``hil-run --backend linux`` says so and exits 2."""
