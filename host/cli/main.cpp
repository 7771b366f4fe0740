#include <cstdio>

int main() {
  std::puts("massreach");
  return 0;
}
