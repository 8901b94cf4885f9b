#!/usr/bin/env bash
# Builds the seed corpora fuzz/corpus/<target>/ from small slices of the real recordings
# (ACCELCAL_DATA, default /work/shared/data; skipped with a note when absent) and from
# simulator output. Only this script is committed: the corpora are derived, and the fuzzer
# grows them anyway.
#
# Every target reads its first byte(s) as a selector (format, column map, chunk length), so
# each seed is written as <selector bytes><payload>.
set -euo pipefail
cd "$(dirname "$0")"
FUZZ=$PWD
DATA=${ACCELCAL_DATA:-/work/shared/data}
OUT=${1:-$FUZZ/corpus}
TMP=$(mktemp -d)
trap 'rm -rf "$TMP"' EXIT

# The simulator is the release binary of the main crate.
BIN=${ACCELCAL_BIN:-}
if [ -z "$BIN" ]; then
  (cd .. && cargo build --release --quiet --bin accelcal)
  BIN=$(cd .. && cargo metadata --format-version 1 --no-deps \
    | sed -n 's/.*"target_directory":"\([^"]*\)".*/\1/p')/release/accelcal
fi

TARGETS="decode_text decode_witmotion decode_mavlink decode_xsens decode_vectornav decode_mip decode_csvhead core_feed detect params_doc config_file state_file"
for t in $TARGETS; do mkdir -p "$OUT/$t"; done

# seed TARGET NAME PREFIX(printf format) FILE [OFFSET [LEN]]: a LEN-byte slice from OFFSET.
seed() {
  local t=$1 name=$2 prefix=$3 file=$4 off=${5:-0} len=${6:-4096}
  { printf "$prefix"; dd if="$file" iflag=skip_bytes,count_bytes skip="$off" count="$len" status=none; } \
    > "$OUT/$t/$name"
}

sim() { "$BIN" simulate --fast --seed 7 "$@" 2>/dev/null; }

# --- simulator output ---
sim --format text --poses 3 --hold-s 0.5 --output "$TMP/text.csv"
sim --format text-notime --poses 3 --hold-s 0.5 --output "$TMP/notime.csv"
sim --format text --poses 3 --hold-s 0.5 --garbage-rate 0.01 --corrupt-rate 0.02 \
  --drop-rate 0.005 --output "$TMP/faulty.csv"
sim --format witmotion --poses 3 --hold-s 0.5 --output "$TMP/wit.bin"
sim --format witmotion --gyro --poses 3 --hold-s 0.5 --output "$TMP/witgyro.bin"
sim --format witmotion --poses 3 --hold-s 0.5 --garbage-rate 0.01 --corrupt-rate 0.02 \
  --drop-rate 0.005 --output "$TMP/witfaulty.bin"
sim --format mavlink --units counts --poses 3 --hold-s 0.5 --output "$TMP/mav.bin"
sim --format mavlink --units counts --poses 3 --hold-s 0.5 --garbage-rate 0.002 \
  --corrupt-rate 0.05 --drop-rate 0.0005 --output "$TMP/mavfaulty.bin"
# The vendor IMU formats: clean and with line faults (MIP carries g).
for v in xsens vectornav mip; do
  u=ms2; [ "$v" = mip ] && u=g
  sim --format "$v" --units "$u" --poses 3 --hold-s 0.5 --output "$TMP/$v.bin"
  sim --format "$v" --units "$u" --poses 3 --hold-s 0.5 --garbage-rate 0.01 --corrupt-rate 0.02 \
    --drop-rate 0.005 --output "$TMP/${v}faulty.bin"
done
# Enough holds for the core to collect poses and fit: low rate keeps the seed small.
sim --format text --rate 20 --poses 12 --hold-s 1.5 --output "$TMP/core.csv"
sim --format witmotion --rate 20 --poses 12 --hold-s 1.5 --output "$TMP/core.bin"
sim --format text --poses 2 --truth "$TMP/truth.json" --output /dev/null
sim --format text --poses 2 --truth "$TMP/truth.toml" --output /dev/null

seed decode_text sim_t_x_y_z '\x00\x00' "$TMP/text.csv"
seed decode_text sim_x_y_z '\x01\x01' "$TMP/notime.csv"
seed decode_text sim_faulty '\x00\x03' "$TMP/faulty.csv"
seed decode_text sim_label '\x81\x02' "$TMP/notime.csv" 0 1024
seed decode_witmotion sim '\x00\x00' "$TMP/wit.bin"
seed decode_witmotion sim_gyro '\x00\x00' "$TMP/witgyro.bin"
seed decode_witmotion sim_faulty '\x01\x04' "$TMP/witfaulty.bin"
seed decode_mavlink sim_raw_imu '\x00\x00' "$TMP/mav.bin"
seed decode_mavlink sim_faulty '\x18\x04' "$TMP/mavfaulty.bin"
# pymavlink's fixture (v1/v2, signed, SCALED_IMU2, HIGHRES_IMU, a bad CRC), read as each message.
mavfix=../crates/accelcal-core/tests/data/mavlink_pymavlink.bin
for sel in 0 2 4; do
  seed decode_mavlink "pymavlink_$sel" "\\x0$sel\\x01" "$mavfix"
done
for v in xsens vectornav mip; do
  seed "decode_$v" sim '\x00\x00' "$TMP/$v.bin"
  seed "decode_$v" sim_faulty '\x01\x04' "$TMP/${v}faulty.bin"
  seed "decode_$v" sim_bytewise '\x03\x00' "$TMP/$v.bin" 0 512
done
seed core_feed text '\x00' "$TMP/core.csv" 0 100000
seed core_feed witmotion '\x06' "$TMP/core.bin" 0 100000
seed core_feed notime_chunked '\x45' "$TMP/notime.csv"
seed params_doc truth_json '\x00' "$TMP/truth.json"
seed params_doc truth_toml '\x01' "$TMP/truth.toml"

# Phone exports, rewritten from the simulator's t,x,y,z lines (m/s²).
rows() { tr -d '\r' < "$TMP/text.csv" | grep -E '^[0-9]' | sed -n 1,60p; }
{
  echo '"Time (s)","Acceleration x (m/s^2)","Acceleration y (m/s^2)","Acceleration z (m/s^2)","Absolute acceleration (m/s^2)"'
  rows | awk -F, '{printf "%s,%s,%s,%s,%.4f\n",$1,$2,$3,$4,sqrt($2*$2+$3*$3+$4*$4)}'
} > "$TMP/phyphox_comma.csv"
{
  printf '"Time (s)";"Acceleration x (m/s^2)";"Acceleration y (m/s^2)";"Acceleration z (m/s^2)"\n'
  rows | awk -F, '{a=$1;b=$2;c=$3;d=$4; gsub(/\./,",",a);gsub(/\./,",",b);gsub(/\./,",",c);gsub(/\./,",",d); print a";"b";"c";"d}'
} > "$TMP/phyphox_semicolon.csv"
{
  printf '"Time (s)"\t"Acceleration x (m/s^2)"\t"Acceleration y (m/s^2)"\t"Acceleration z (m/s^2)"\n'
  rows | tr ',' '\t'
} > "$TMP/phyphox_tab.csv"
{
  echo '"Time (s)","Linear Acceleration x (m/s^2)","Linear Acceleration y (m/s^2)","Linear Acceleration z (m/s^2)"'
  rows | head -n 5
} > "$TMP/phyphox_linear.csv"
{
  echo 'time,seconds_elapsed,z,y,x'
  rows | awk -F, '{printf "%d,%s,%s,%s,%s\n",1700000000000000000+$1*1e9,$1,$4,$3,$2}'
} > "$TMP/sensorlogger.csv"
{
  echo 'time,gFx,gFy,gFz,TgF'
  rows | awk -F, '{printf "%s,%.5f,%.5f,%.5f,1.0\n",$1,$2/9.80665,$3/9.80665,$4/9.80665}'
} > "$TMP/physicstoolbox.csv"
{
  echo 'Fs,100'
  echo 't,ax,ay,az'
  rows | awk -F, '{printf "%d,%s,%s,%s\n",$1*1000,$2,$3,$4}'
} > "$TMP/named.csv"

seed decode_csvhead phyphox_comma '\x00\x00' "$TMP/phyphox_comma.csv"
seed decode_csvhead phyphox_semicolon '\x00\x02' "$TMP/phyphox_semicolon.csv"
seed decode_csvhead phyphox_tab '\x00\x03' "$TMP/phyphox_tab.csv"
seed decode_csvhead phyphox_linear '\x00\x01' "$TMP/phyphox_linear.csv"
seed decode_csvhead sensorlogger '\x01\x00' "$TMP/sensorlogger.csv"
seed decode_csvhead physicstoolbox '\x02\x04' "$TMP/physicstoolbox.csv"
seed decode_csvhead named '\x03\x05' "$TMP/named.csv"
seed core_feed phyphox '\x03' "$TMP/phyphox_comma.csv"

# detect: <name length><arg selector><name><head>
dseed() { # NAME FILE SEL SEEDNAME
  local n=${#1}
  { printf "\\x$(printf %02x "$n")\\x$(printf %02x "$3")%s" "$1"; dd if="$2" iflag=count_bytes count=4096 status=none; } \
    > "$OUT/detect/$4"
}
dseed capture.csv "$TMP/text.csv" 0 sim_text
dseed log.txt "$TMP/notime.csv" 1 sim_notime
dseed imu.bin "$TMP/wit.bin" 0 sim_wit
dseed "Raw Data.csv" "$TMP/phyphox_comma.csv" 0 phyphox
dseed "Accelerometer.csv" "$TMP/phyphox_linear.csv" 3 phyphox_linear
dseed TotalAcceleration.csv "$TMP/sensorlogger.csv" 0 sensorlogger
dseed Accelerometer.csv "$TMP/sensorlogger.csv" 4 sensorlogger_acc
dseed physics.csv "$TMP/physicstoolbox.csv" 5 physicstoolbox

# The daemon's configuration: the shipped example, and small variants of it.
cfg=../config/accelcal.toml
if [ -f "$cfg" ]; then
  cp "$cfg" "$OUT/config_file/shipped"
  sed 's/^format = "text"/format = "witmotion"/; s/^port = .*/file = "session.log"/' "$cfg" \
    > "$OUT/config_file/witmotion_file"
  grep -v '^#' "$cfg" | grep -v '^ *$' | sed 's/^g = .*/latitude_deg = 48.15/' \
    > "$OUT/config_file/latitude"
fi
printf '[input]\nport = "-"\n' > "$OUT/config_file/minimal"
printf '[input]\nvid = 0x1a86\npid = 0x7523\nserial = "A5"\nformat = "text"\ncolumns = "x,y,z,_,_,_"\n' \
  > "$OUT/config_file/usb"

# State files (selector: low bit 0 = WitMotion, 1 = text t,x,y,z), six poses of a 1 g sensor.
poses='[{"mean":[9.8,0.1,0.2],"var":[0.001,0.001,0.001],"n":300,"t_start_s":1.0,"t_end_s":4.0},
{"mean":[-9.7,0.0,0.1],"var":[0.001,0.002,0.001],"n":300,"t_start_s":6.0,"t_end_s":9.0},
{"mean":[0.1,9.9,0.0],"var":[0.001,0.001,0.001],"n":300,"t_start_s":11.0,"t_end_s":14.0},
{"mean":[0.0,-9.8,0.2],"var":[0.001,0.001,0.003],"n":300,"t_start_s":16.0,"t_end_s":19.0},
{"mean":[0.2,0.1,9.8],"var":[0.001,0.001,0.001],"n":300,"t_start_s":21.0,"t_end_s":24.0},
{"mean":[0.0,0.2,-9.8],"var":[0.001,0.001,0.001],"n":300,"t_start_s":26.0,"t_end_s":29.0}]'
printf '\x00{"version":1,"device":"stdin","format":{"format":"witmotion","rate_hz":100.0},"model":"seed9","poses":%s}\n' \
  "$poses" > "$OUT/state_file/witmotion"
printf '\x01{"version":1,"device":"stdin","format":{"format":"text","columns":"t,x,y,z","rate_hz":null,"time_unit":"s","label":null},"model":"seed9","poses":%s}\n' \
  "$poses" > "$OUT/state_file/text"
printf '\x00{"version":1,"device":"stdin","format":{"format":"witmotion","rate_hz":100.0},"model":"seed9","poses":[]}\n' \
  > "$OUT/state_file/empty"

# --- real recordings ---
if [ -d "$DATA" ]; then
  mpu=$DATA/mpu6050-tomisuarez/example_data_calibration.csv
  still=$DATA/mpu6050-tomisuarez/imu_static_test.csv
  xsens=$DATA/imu_tk/xsens_acc.mat
  if [ -f "$mpu" ]; then
    seed decode_text mpu6050_head '\x02\x00' "$mpu"
    seed decode_text mpu6050_mid '\x02\x05' "$mpu" 150000
    seed decode_text mpu6050_static '\x02\x06' "$still" 0 2048
    seed core_feed mpu6050 '\x01' "$mpu" 0 60000
    dseed example_data_calibration.csv "$mpu" 0 mpu6050
  fi
  if [ -f "$xsens" ]; then
    seed decode_text xsens_head '\x00\x00' "$xsens"
    seed decode_text xsens_mid '\x00\x04' "$xsens" 1600000
    seed decode_text xsens_tail '\x00\x03' "$xsens" 3320000
    seed core_feed xsens '\x00' "$xsens" 0 60000
    dseed xsens_acc.mat "$xsens" 0 xsens
    dseed xsens_acc.mat "$xsens" 6 xsens_imutk
  fi
else
  echo "seed-corpus: $DATA not found; corpus from the simulator only" >&2
fi

for t in $TARGETS; do printf '%s: %s seeds\n' "$t" "$(ls "$OUT/$t" | wc -l)"; done
