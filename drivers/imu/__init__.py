"""IMU drivers: a typed async interface and one module per output format."""

from turncal.drivers.imu.base import Imu, ImuError, ImuInfo, ImuTimeout, SampleBlock

__all__ = ["Imu", "ImuError", "ImuInfo", "ImuTimeout", "SampleBlock"]
