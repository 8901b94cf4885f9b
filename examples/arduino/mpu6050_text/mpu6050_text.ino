// A minimal MPU-6050 sketch for accelcal: one line per sample, `t,x,y,z\n` at 115200 baud,
// t in microseconds since boot, x y z the raw accelerometer counts (±2 g: ~16384 per g).
// The daemon's matching configuration:
//   [input]
//   port = "/dev/ttyACM0"        # or /dev/serial/by-id/...
//   baud = 115200
//   format = "text"
//   columns = "t,x,y,z"
//   time_unit = "us"
// Check what arrives with `accelcal probe /dev/ttyACM0` before starting the daemon.
// Wiring: MPU-6050 SDA/SCL to the board's I2C pins, VCC 3.3 V, GND; AD0 low (address 0x68).
#include <Wire.h>

const uint8_t MPU = 0x68;
const unsigned long PERIOD_US = 10000;  // 100 Hz

static void writeReg(uint8_t reg, uint8_t value) {
  Wire.beginTransmission(MPU);
  Wire.write(reg);
  Wire.write(value);
  Wire.endTransmission();
}

void setup() {
  Serial.begin(115200);
  Wire.begin();
  Wire.setClock(400000);
  writeReg(0x6B, 0x01);  // PWR_MGMT_1: wake up, PLL with the X gyro as clock
  writeReg(0x1A, 0x03);  // CONFIG: digital low-pass ~44 Hz (less noise per sample)
  writeReg(0x1C, 0x00);  // ACCEL_CONFIG: ±2 g
  Serial.println("# accelcal mpu6050_text: t_us,ax,ay,az");
}

void loop() {
  static unsigned long next = micros();
  if ((long)(micros() - next) < 0) return;
  next += PERIOD_US;
  unsigned long t = micros();
  Wire.beginTransmission(MPU);
  Wire.write(0x3B);  // ACCEL_XOUT_H
  if (Wire.endTransmission(false) != 0) return;
  if (Wire.requestFrom(MPU, (uint8_t)6) != 6) return;
  int16_t ax = (Wire.read() << 8) | Wire.read();
  int16_t ay = (Wire.read() << 8) | Wire.read();
  int16_t az = (Wire.read() << 8) | Wire.read();
  Serial.print(t);
  Serial.print(',');
  Serial.print(ax);
  Serial.print(',');
  Serial.print(ay);
  Serial.print(',');
  Serial.println(az);
}
