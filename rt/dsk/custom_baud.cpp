// Arbitrary serial rates (12 Mbaud for an FT232H, say) through the kernel's termios2/BOTHER,
// which the POSIX termios API and Boost.Asio's baud_rate (standard Bnnn rates only) cannot set.
// Its own file: <asm/termbits.h> and glibc's <termios.h> define the same names.
#include <asm/termbits.h>
#include <sys/ioctl.h>

#include <cerrno>

namespace gl::rt::dsk {

int set_custom_baud(int fd, int baud) noexcept {
  struct termios2 t {};
  if (ioctl(fd, TCGETS2, &t) != 0) return errno;
  t.c_cflag &= ~CBAUD;
  t.c_cflag |= BOTHER;
  t.c_ispeed = static_cast<speed_t>(baud);
  t.c_ospeed = static_cast<speed_t>(baud);
  t.c_cflag &= ~(CBAUD << IBSHIFT);
  t.c_cflag |= BOTHER << IBSHIFT;
  if (ioctl(fd, TCSETS2, &t) != 0) return errno;
  return 0;
}

}  // namespace gl::rt::dsk
