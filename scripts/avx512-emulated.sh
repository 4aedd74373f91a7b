#!/usr/bin/env bash
# The nn, agents and end-to-end tests on the AVX-512 kernel path, on a CPU
# without AVX-512: Debian's Bochs (built with EVEX) emulates a Skylake-X,
# which boots Debian's kernel from an ISO whose initramfs holds busybox and
# the test binaries. They run with BATCHRL_KERNELS=avx512, so the committed
# fingerprints prove that the `avx512` path gives the same bits as the
# others, on any x86-64 machine. Slow (Bochs computes every float lane in
# software): see the timings in docs/RELIABILITY.md.
#
#   scripts/avx512-emulated.sh [TEST...]   (default: fingerprints nn determinism)
#
# TEST names a test binary of the nn, agents or e2e crate (`nn` and `agents`
# are their unit tests, the others their tests/ files, e.g. `same_numbers`,
# the smoke sweep's payload fingerprints). Needs root for apt-get
# (Debian's bochs, bochsbios, vgabios, bochs-term, busybox-static, isolinux,
# xorriso and a linux-image package). Work files go to target/avx512-emulated.
# Exit 0 when every named binary passed on the emulated CPU, 1 otherwise.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)
work=$root/target/avx512-emulated
tests=("$@")
[[ ${#tests[@]} -gt 0 ]] || tests=(fingerprints nn determinism)
timeout_s=${AVX512_EMULATED_TIMEOUT:-14400}

say() { echo "avx512-emulated: $*" >&2; }

# Debian's packages for the emulator, the initramfs and the ISO.
need=()
for p in bochs bochsbios vgabios bochs-term busybox-static isolinux syslinux-common xorriso; do
    dpkg -s "$p" >/dev/null 2>&1 || need+=("$p")
done
if [[ ${#need[@]} -gt 0 ]]; then
    if [[ $(id -u) -ne 0 ]]; then
        say "needs Debian's ${need[*]} (apt-get install as root)"
        exit 1
    fi
    say "installing ${need[*]}"
    apt-get install -y "${need[@]}" >/dev/null 2>&1 ||
        { apt-get update >/dev/null && apt-get install -y "${need[@]}" >/dev/null; }
fi

mkdir -p "$work"
cd "$work"

# The kernel: the image linux-image-amd64 points at, unpacked once.
if [[ ! -f vmlinuz ]]; then
    image_name() { apt-cache depends linux-image-amd64 | awk '/Depends: linux-image-/ {print $2; exit}'; }
    download() { apt-get -o APT::Sandbox::User=root download "$1" >/dev/null 2>&1; }
    rm -rf kpkg ./*.deb
    image=$(image_name)
    if [[ -z $image ]] || ! download "$image"; then
        apt-get update >/dev/null
        image=$(image_name)
        [[ -n $image ]] || { say "apt-cache names no linux-image package"; exit 1; }
        download "$image" || { say "apt-get download $image failed"; exit 1; }
    fi
    say "unpacking $image"
    dpkg-deb -x ./*.deb kpkg
    cp kpkg/boot/vmlinuz-* vmlinuz
    rm -rf kpkg ./*.deb
fi

# The test binaries, built on the host (the CPU is detected at run time).
say "building batchrl and the nn, agents and e2e tests"
(cd "$root" && cargo build --release --locked -p runner)
(cd "$root" && cargo test --release --locked -p nn -p agents -p e2e --no-run) 2>&1 |
    sed -n 's/^ *Executable \(unittests \)\?\([^ ]*\) (\(.*\))$/\2 \3/p' >binaries.txt
binary_of() {
    local name=$1
    awk -v n="$name" '{
        src = $1; sub(/.*\//, "", src); sub(/\.rs$/, "", src)
        if (src == "lib") { bin = $2; sub(/.*\//, "", bin); sub(/-[0-9a-f]+$/, "", bin); src = bin }
        if (src == n) { print $2; exit }
    }' binaries.txt
}

# The initramfs: busybox, the binaries, their shared libraries and the
# files the tests read, all at the paths they were built with (an e2e test
# finds batchrl next to its deps/ directory, and batchrl finds libmujoco by
# its rpath).
rm -rf initramfs
mkdir -p initramfs/{bin,dev,proc,sys,tmp}
cp "$(dpkg -L busybox-static | grep '/bin/busybox$')" initramfs/bin/busybox
put() { # put FILE...: copy each (programs stripped), with its libraries
    local f lib
    for f in "$@"; do
        mkdir -p "initramfs$(dirname "$f")"
        cp -L "$f" "initramfs$f"
        [[ $f == *.so* ]] || strip "initramfs$f"
        for lib in $(ldd "$f" 2>/dev/null | grep -o '/[^ ]*' || true); do
            [[ -e initramfs$lib ]] || put "$lib"
        done
    done
}
runs=()
for t in "${tests[@]}"; do
    b=$(binary_of "$t")
    [[ -n $b ]] || { say "no test binary named $t in the nn, agents or e2e crate"; exit 1; }
    put "$root/$b"
    runs+=("$root/$b")
    if [[ -f $root/tests/tests/$t.rs ]]; then # an e2e test: it drives batchrl
        put "$root/target/release/batchrl"
        mkdir -p "initramfs$root/tests"
        cp -r "$root/tests/specs" "$root/tests/fingerprints" "initramfs$root/tests/"
    fi
done
fp=$root/crates/agents/tests/fingerprints.txt
mkdir -p "initramfs$(dirname "$fp")"
cp "$fp" "initramfs$fp"
{
    echo '#!/bin/busybox sh'
    echo '/bin/busybox --install -s /bin'
    echo 'mount -t proc proc /proc; mount -t sysfs sys /sys; mount -t devtmpfs dev /dev'
    echo 'export BATCHRL_KERNELS=avx512 RUST_BACKTRACE=1'
    echo 'echo "=== cpu flags: $(grep -m1 flags /proc/cpuinfo | tr " " "\n" | grep -E "^(avx|fma)" | tr "\n" " ")"'
    for i in "${!tests[@]}"; do
        t=${tests[$i]}
        echo "echo \"=== start $t\"; ${runs[$i]} --test-threads=1 2>&1; echo \"=== rc $t \$?\""
    done
    # poweroff -f does not wait for the serial line: give it time to drain.
    echo 'echo "=== all done"; sleep 3; poweroff -f'
} >initramfs/init
chmod +x initramfs/init
(cd initramfs && find . | ./bin/busybox cpio -o -H newc 2>/dev/null | gzip -1 >../initrd.gz)

# The ISO. Bochs 2.7 reports the standard-format size for XSAVES's compacted
# area, so Linux would turn XSAVE (and with it AVX) off: clearcpuid keeps it
# on the standard format.
rm -rf iso
mkdir -p iso/isolinux
cp /usr/lib/ISOLINUX/isolinux.bin /usr/lib/syslinux/modules/bios/ldlinux.c32 iso/isolinux/
cp vmlinuz initrd.gz iso/
cat >iso/isolinux/isolinux.cfg <<'EOF'
DEFAULT linux
PROMPT 0
TIMEOUT 0
LABEL linux
  KERNEL /vmlinuz
  APPEND initrd=/initrd.gz rdinit=/init console=ttyS0,115200 quiet nosmp idle=halt lsm= mitigations=off clearcpuid=xsaves,xsavec
EOF
xorriso -as mkisofs -o boot.iso -b isolinux/isolinux.bin -c isolinux/boot.cat \
    -no-emul-boot -boot-load-size 4 -boot-info-table iso >/dev/null 2>&1

cat >bochsrc <<'EOF'
megs: 1024
cpu: model=corei7_skylake_x, count=1, ips=200000000
romimage: file=/usr/share/bochs/BIOS-bochs-latest
vgaromimage: file=/usr/share/vgabios/vgabios.bin
ata0-master: type=cdrom, path=boot.iso, status=inserted
boot: cdrom
com1: enabled=1, mode=file, dev=serial.txt
display_library: term
log: bochs.log
panic: action=fatal
info: action=ignore
clock: sync=none
EOF
echo c >debugger.rc # Debian's Bochs has its debugger on: continue at once

# Bochs's term display needs a terminal: `script` gives it one.
rm -f serial.txt
say "booting the emulated Skylake-X (progress: $work/serial.txt)"
script -q -c "bochs -q -f bochsrc -rc debugger.rc" /dev/null </dev/null >bochs.out 2>&1 &
emu=$!
drain=
# SIGTERM sends Bochs's debugger to its prompt: stop Bochs with SIGKILL.
trap 'pkill -KILL -P $emu 2>/dev/null || true; kill $emu $drain 2>/dev/null || true' EXIT
# With the debugger built in, the term display draws on a pty of its own,
# and Bochs stalls once that pty's buffer is full: read it.
screen=
for _ in $(seq 120); do
    screen=$(grep -a -o 'connected to screen "[^"]*"' bochs.out | sed 's/.*"\(.*\)"/\1/') &&
        [[ -n $screen ]] && break
    sleep 1
done
[[ -n $screen ]] || { say "Bochs did not start (see $work/bochs.out)"; exit 1; }
stty -F "$screen" raw -echo
cat "$screen" >/dev/null 2>&1 &
drain=$!
start=$SECONDS
shown=0
while kill -0 $emu 2>/dev/null && ! grep -q '^=== all done' serial.txt 2>/dev/null; do
    if ((SECONDS - start > timeout_s)); then
        say "timed out after $timeout_s s"
        break
    fi
    sleep 10
    if [[ -f serial.txt ]]; then
        n=$(grep -c '^=== \|^test \|^test result' serial.txt || true)
        if ((n > shown)); then
            grep '^=== \|^test \|^test result' serial.txt | tail -n $((n - shown)) | tr -d '\r' >&2
            shown=$n
        fi
    fi
done

# The serial console ends its lines with CR LF.
tr -d '\r' <serial.txt >serial.log 2>/dev/null || true
status=0
grep -q '^=== cpu flags: .*avx512f' serial.log || {
    say "the emulated CPU showed no avx512f to Linux"
    status=1
}
for t in "${tests[@]}"; do
    if grep -q "^=== rc $t 0$" serial.log; then
        say "$t: passed on the emulated AVX-512 CPU"
    else
        say "$t: FAILED or did not finish (see $work/serial.log)"
        status=1
    fi
done
exit $status
