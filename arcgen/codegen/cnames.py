"""Identifiers a model's `name` must not take: it prefixes every generated C symbol (`NAME_step`,
`NAME_state`), and its upper case is the header guard (`NAME_H`) and the prefix of the macros.

Refused (C11 §7.1.3, C23 §6.4.2, §7.33): a leading underscore or a double underscore (reserved to the
implementation; `_math` would make the guard `_MATH_H`, glibc's own); the keywords of C89 to C23 and of
C++ (a header may be included from C++); the names of the C standard library's functions, macros and
types, <math.h>'s with their `f` and `l` forms; and names whose generated macros fall in a reserved
macro space of <math.h>, which every generated file includes (`FP_…`, `MATH_…`, `cr_…`).
C23 made the other future-library prefixes (`is…`, `to…`, `str…`, `mem…`, `E…`) only potentially
reserved, so `total` or `stroke_rig` are accepted.
"""

from __future__ import annotations

import re

# A step's name: lower case C identifier characters (the model file's `name`, checked again on load).
NAME_PATTERN = re.compile(r"[a-z_][a-z0-9_]*\Z")

C_KEYWORDS = frozenset("""
auto break case char const continue default do double else enum extern float for goto if inline int long
register restrict return short signed sizeof static struct switch typedef union unsigned void volatile while
alignas alignof bool constexpr false nullptr static_assert thread_local true typeof typeof_unqual
asm fortran
and and_eq bitand bitor catch class compl concept consteval constinit co_await co_return co_yield
const_cast decltype delete dynamic_cast explicit export friend mutable namespace new noexcept not not_eq
operator or or_eq private protected public reinterpret_cast requires static_cast template this throw try
typeid typename using virtual wchar_t xor xor_eq char8_t char16_t char32_t
""".split())

_MATH_FUNCTIONS = """
acos asin atan atan2 cos sin tan acosh asinh atanh cosh sinh tanh exp exp2 expm1 frexp ilogb ldexp log
log10 log1p log2 logb modf scalbn scalbln cbrt fabs hypot pow sqrt erf erfc lgamma tgamma ceil floor
nearbyint rint lrint llrint round lround llround trunc fmod remainder remquo copysign nan nextafter
nexttoward fdim fmax fmin fma acospi asinpi atanpi atan2pi cospi sinpi tanpi exp10 exp10m1 exp2m1 log10p1
logp1 log2p1 compoundn pown powr rootn rsqrt roundeven fromfp ufromfp fromfpx ufromfpx fmaximum fminimum
fmaximum_mag fminimum_mag fmaximum_num fminimum_num fmaximum_mag_num fminimum_mag_num nextup nextdown
canonicalize llogb fadd dadd fsub dsub fmul dmul fdiv ddiv ffma dfma fsqrt dsqrt getpayload setpayload
setpayloadsig totalorder totalordermag issignaling iscanonical issubnormal iszero
""".split()
_MATH_MACROS = """
fpclassify isfinite isinf isnan isnormal signbit isgreater isgreaterequal isless islessequal islessgreater
isunordered iseqsig float_t double_t math_errhandling huge_val huge_valf huge_vall infinity nan_ fp_fast_fma
fp_infinite fp_nan fp_normal fp_subnormal fp_zero fp_ilogb0 fp_ilogbnan math_errno math_errexcept
""".split()
_LIBRARY = """
abort abs atexit at_quick_exit atof atoi atol atoll bsearch calloc div exit _exit free getenv labs ldiv llabs
lldiv malloc mblen mbstowcs mbtowc qsort quick_exit rand realloc srand strtod strtof strtol strtold strtoll
strtoul strtoull system wcstombs wctomb aligned_alloc free_sized free_aligned_sized memalignment
clearerr fclose feof ferror fflush fgetc fgetpos fgets fopen fprintf fputc fputs fread freopen fscanf fseek
fsetpos ftell fwrite getc getchar gets perror printf putc putchar puts remove rename rewind scanf setbuf
setvbuf snprintf sprintf sscanf tmpfile tmpnam ungetc vfprintf vfscanf vprintf vscanf vsnprintf vsprintf
vsscanf stdin stdout stderr eof bufsiz filename_max fopen_max l_tmpnam seek_cur seek_end seek_set tmp_max
file fpos_t
memchr memcmp memcpy memmove memset memccpy memset_explicit strcat strchr strcmp strcoll strcpy strcspn
strdup strndup strerror strlen strncat strncmp strncpy strpbrk strrchr strspn strstr strtok strxfrm
isalnum isalpha isblank iscntrl isdigit isgraph islower isprint ispunct isspace isupper isxdigit tolower
toupper
clock difftime mktime time asctime ctime gmtime localtime strftime timespec_get timespec_getres timegm
clock_t time_t tm timespec clocks_per_sec
assert errno edom eilseq erange static_assert offsetof null size_t ptrdiff_t max_align_t nullptr_t
unreachable va_list va_start va_arg va_end va_copy setjmp longjmp jmp_buf signal raise sig_atomic_t
setlocale localeconv lconv
int8_t int16_t int32_t int64_t uint8_t uint16_t uint32_t uint64_t intptr_t uintptr_t intmax_t uintmax_t
int_least8_t int_fast8_t char_bit int_max int_min long_max long_min uint_max dbl_max dbl_min flt_max
flt_min flt_epsilon dbl_epsilon
feclearexcept fegetexceptflag feraiseexcept fesetexceptflag fetestexcept fegetround fesetround fegetenv
feholdexcept fesetenv feupdateenv fenv_t fexcept_t
cabs cacos cacosh carg casin casinh catan catanh ccos ccosh cexp cimag clog conj cpow cproj creal csin
csinh csqrt ctan ctanh complex imaginary cmplx cmplxf cmplxl
btowc fgetwc fgetws fputwc fputws fwide fwprintf fwscanf getwc getwchar mbrlen mbrtowc mbsinit mbsrtowcs
putwc putwchar swprintf swscanf ungetwc vfwprintf vswprintf vwprintf wcrtomb wcscat wcschr wcscmp wcscoll
wcscpy wcscspn wcsftime wcslen wcsncat wcsncmp wcsncpy wcspbrk wcsrchr wcsrtombs wcsspn wcsstr wcstod
wcstok wcstol wcstoul wcsxfrm wctob wmemchr wmemcmp wmemcpy wmemmove wmemset wprintf wscanf wint_t wctype
wctrans iswalpha towlower towupper
thrd_create thrd_join mtx_lock mtx_unlock cnd_wait call_once once_flag kill_dependency
main noreturn
""".split()
C_LIBRARY = frozenset(
    [*_MATH_FUNCTIONS, *(f + s for f in _MATH_FUNCTIONS for s in ("f", "l")), *_MATH_MACROS, *_LIBRARY])

# prefixes C reserves (C11 §7.31, C23 §7.33): macros FP_, MATH_ and functions cr_ to <math.h>, atomic_,
# memory_order_ to <stdatomic.h>, cnd_, mtx_, thrd_, tss_ to <threads.h>; the generated symbols are `name_…`
RESERVED_PREFIX = re.compile(r"(?:fp_|math_|cr_|atomic_|memory_order_|cnd_|mtx_|thrd_|tss_)")


def reserved_reason(name: str) -> str | None:
    """Why `name` (already a lower-case identifier) cannot prefix generated C, or None if it can."""
    if name.startswith("_"):
        return "a leading underscore is reserved to the C implementation"
    if "__" in name:
        return "a double underscore is reserved to the C implementation"
    if name in C_KEYWORDS:
        return "it is a keyword of C or C++"
    if name in C_LIBRARY:
        return "it is the name of a C standard library function, macro or type"
    prefix = RESERVED_PREFIX.match(name + "_")
    if prefix:
        return f"generated symbols starting {prefix.group(0)} or {prefix.group(0).upper()} are reserved by the C standard"
    return None
